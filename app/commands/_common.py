"""Options shared by commands that read the configuration."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.config import LoadedSettings, load_settings
from app.logging_setup import configure_logging, raised_level

# flag -> (settings key, argparse kwargs)
_SETTING_FLAGS: dict[str, tuple[str, dict[str, Any]]] = {
    "--resolution": ("resolution", {"type": str, "metavar": "16|64",
                                    "help": "zones per sensor: 16 (4x4) or 64 (8x8)"}),
    "--ranging-hz": ("ranging_hz", {"type": int, "metavar": "HZ",
                                    "help": "ranging frequency (1-60 at 4x4, 1-15 at 8x8)"}),
    "--estimator": ("estimator", {"metavar": "paper|paper-program|best",
                                  "help": "position estimator"}),
    "--firmware": ("firmware_path", {"type": Path, "metavar": "FILE",
                                     "help": "VL53L7CX firmware image to upload"}),
    "--data-dir": ("data_dir", {"type": Path, "metavar": "DIR",
                                "help": "where learned state and imported firmware live"}),
    "--log-level": ("log_level", {"metavar": "LEVEL", "help": "debug, info, warning or error"}),
}


def add_config_options(parser: argparse.ArgumentParser, *, service: bool = False) -> None:
    """``--config FILE`` plus the flags that override single settings."""
    parser.add_argument("--config", type=Path, metavar="FILE",
                        help="TOML config (default ./tof-tracker.toml, then "
                        "/etc/tof-tracker/config.toml)")
    for flag, (dest, kwargs) in _SETTING_FLAGS.items():
        parser.add_argument(flag, dest=f"set_{dest}", default=None, **kwargs)
    if service:
        parser.add_argument("--host", dest="set_host", default=None,
                            help="HTTP listen address (default 127.0.0.1; 0.0.0.0 for the LAN)")
        parser.add_argument("--port", dest="set_port", type=int, default=None,
                            help="HTTP port (default 8000)")
        parser.add_argument("--viser-port", dest="set_viser_port", type=int, default=None,
                            help="3D scene port (default 8080)")
        parser.add_argument("--no-3d", dest="set_enable_3d", action="store_const", const=False,
                            default=None, help="run without the viser 3D scene")


def settings_from_args(args: argparse.Namespace) -> LoadedSettings:
    """Load settings with this command's flags on top, and set up logging from them."""
    cli = {k.removeprefix("set_"): v for k, v in vars(args).items()
           if k.startswith("set_") and v is not None}
    loaded = load_settings(cli, config_file=getattr(args, "config", None))
    verbose = int(getattr(args, "verbose", 0) or 0)
    configure_logging(raised_level(loaded.settings.log_level, verbose),
                      loaded.settings.log_format)
    return loaded
