"""``tof-tracker config show|check``: the effective configuration and file validation."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from app.commands._common import add_config_options, settings_from_args
from app.config import validate_config_file


def register(sub: Any) -> None:
    parser = sub.add_parser("config", help="show the effective configuration or check a file",
                            description="Show the effective configuration, or validate a file.")
    cmds = parser.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    show = cmds.add_parser("show", help="print the effective configuration and each value's "
                           "source")
    add_config_options(show, service=True)
    show.add_argument("--json", action="store_true", help="print JSON")
    show.set_defaults(func=_show)
    check = cmds.add_parser("check", help="validate a TOML config file")
    check.add_argument("file", type=Path, metavar="FILE")
    check.set_defaults(func=_check)


def _show(args: argparse.Namespace) -> int:
    loaded = settings_from_args(args)
    data = loaded.settings.public_dict()
    if args.json:
        print(json.dumps({"config_file": str(loaded.config_file) if loaded.config_file else None,
                          "values": data, "sources": loaded.sources}, indent=2))
        return 0
    print(f"# config file: {loaded.config_file or 'none found'}")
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
    from app.config import ConfigError

    if not args.file.is_file():
        raise ConfigError([f"{args.file}: no such file"])
    settings = validate_config_file(args.file)
    print(f"{args.file}: OK ({len(settings.sensors)} sensors, resolution {settings.resolution}, "
          f"{settings.ranging_hz} Hz, estimator {settings.estimator})")
    return 0
