"""``tof-tracker config show|check|init``: the effective configuration, file checks, an example.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from app.commands._common import add_config_options, settings_from_args
from app.config import (
    DEFAULT_CONFIG_PATHS,
    ConfigError,
    example_config,
    searched_config_paths,
    validate_config_file,
)
from app.errors import CliError


def register(sub: Any) -> None:
    parser = sub.add_parser(
        "config", help="show the effective configuration, check a file, write an example",
        description="Show the effective configuration, validate a file (every problem at "
        "once), or write a commented example file to start from.")
    cmds = parser.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    show = cmds.add_parser("show", help="print the effective configuration and each value's "
                           "source")
    add_config_options(show, service=True)
    show.add_argument("--json", action="store_true", help="print JSON")
    show.set_defaults(func=_show)
    check = cmds.add_parser("check", help="validate a TOML config file, listing every problem")
    check.add_argument("file", type=Path, metavar="FILE")
    check.set_defaults(func=_check)
    init = cmds.add_parser("init", help="write a commented example config file",
                           description="Write the commented example configuration (every "
                           "setting, its unit and its allowed values) to FILE, ready to edit.")
    init.add_argument("file", type=Path, nargs="?", default=DEFAULT_CONFIG_PATHS[0],
                      metavar="FILE", help=f"where to write it (default ./"
                      f"{DEFAULT_CONFIG_PATHS[0]}, the first place tof-tracker looks; - for "
                      "stdout)")
    init.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    init.set_defaults(func=_init)


def _show(args: argparse.Namespace) -> int:
    loaded = settings_from_args(args)
    data = loaded.settings.public_dict()
    searched = [str(p) for p in searched_config_paths()]
    if args.json:
        print(json.dumps({"config_file": str(loaded.config_file) if loaded.config_file else None,
                          "searched": searched, "values": data, "sources": loaded.sources},
                         indent=2))
        return 0
    if loaded.config_file is not None:
        print(f"# config file: {loaded.config_file}")
    else:
        print(f"# config file: none found; looked for {', '.join(searched)} (write one with "
              "'tof-tracker config init', or pass --config FILE)")
    for key, value in data.items():
        source = loaded.sources.get(key, "default")
        if key == "sensors":
            print(f"sensors:  # {source}")
            for sensor in value:
                print("  - " + ", ".join(f"{k}={_fmt(k, v)}" for k, v in sensor.items()))
            continue
        if isinstance(value, dict):  # a table such as [mqtt]: each key with its own source
            print(f"[{key}]")
            for sub, item in value.items():
                origin = loaded.sources.get(f"{key}.{sub}", "default")
                print(f"  {sub} = {json.dumps(item)}  # {origin}")
            continue
        print(f"{key} = {json.dumps(value)}  # {source}")
    return 0


def _fmt(key: str, value: Any) -> str:
    return f"0x{value:02x}" if key == "address" else json.dumps(value)


def _check(args: argparse.Namespace) -> int:
    if not args.file.is_file():
        raise ConfigError([f"{args.file}: no such file"])
    settings = validate_config_file(args.file)
    print(f"{args.file}: OK ({len(settings.sensors)} sensors, resolution {settings.resolution}, "
          f"{settings.ranging_hz} Hz, estimator {settings.estimator}, "
          f"{len(settings.zones)} zones)")
    return 0


def _init(args: argparse.Namespace) -> int:
    text = example_config()
    if str(args.file) == "-":
        sys.stdout.write(text)
        return 0
    path: Path = args.file
    if path.is_dir():
        raise CliError(f"{path}: is a directory; give a file name such as {path / 'config.toml'}")
    if path.exists() and not args.force:
        raise CliError(f"{path}: exists; pass --force to overwrite it")
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise CliError(f"cannot write {path}: {exc.strerror or exc}") from None
    print(f"wrote {path}: set the [[sensors]] buses and poses for your rig, then run "
          f"'tof-tracker config check {path}'")
    return 0
