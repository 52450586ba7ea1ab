"""``tof-tracker selftest``: the guided check to run on the first Pi (``--sim``: emulator).

It finds each configured sensor, times the firmware upload (and so the effective bus
speed), ranges at every resolution and rate counting missed, duplicate and corrupt frames,
and checks each sensor's zone orientation with the user's hand ("cover the top half of
sensor left, press Enter"), so a mirrored or rotated mounting shows before any tracking.
It writes ``report.json``, ``report.txt`` and a short ``recording.jsonl`` into ``--out``:
attach that folder to a bug report. Exit status 0 when everything passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from app.commands._common import add_config_options, settings_from_args
from app.errors import CliError


def register(sub: Any) -> None:
    parser = sub.add_parser(
        "selftest", help="guided hardware check of the sensors (about a minute)",
        description="Find, boot, range and orientation-check every configured sensor; writes "
        "a report and a short recording to attach to a bug report.")
    add_config_options(parser)
    parser.add_argument("--sim", action="store_true",
                        help="run against emulated chips (a simulated hand covers the sensor)")
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="where to write report.json, report.txt and recording.jsonl "
                        "(default ./tof-tracker-selftest-<time>)")
    parser.add_argument("--no-hand", action="store_true",
                        help="skip the hand steps (no one at the sensors)")
    parser.add_argument("--seconds", type=float, default=1.0, metavar="S",
                        help="seconds of ranging per resolution and rate (default 1)")
    parser.set_defaults(func=_selftest)


def _drivers(settings: Any, firmware: Any, sim: bool, hand: Any) -> Any:
    from drivers.vl53l7cx import VL53L7CX

    if sim:
        from drivers.emulator import EmulatedBus

        buses = {cfg.id: EmulatedBus(hand, cfg.id, bus_label=f"sim-{cfg.id}")
                 for cfg in settings.sensors}
        return lambda cfg: VL53L7CX(buses[cfg.id], bus_label=f"sim-{cfg.id}",
                                    firmware=firmware)
    from app.service.bus_pool import BusPool
    from app.service.sources import open_gpiod_lpn
    from drivers.buses import open_bus

    pool = BusPool(settings.sensors, open_bus, open_gpiod_lpn)

    def make(cfg: Any) -> VL53L7CX:
        bus = pool.bus(cfg.bus)
        pool.ensure_address(cfg, lambda b, a: VL53L7CX(b, a, bus_label=str(cfg.bus),
                                                       firmware=firmware))
        return VL53L7CX(bus, cfg.address, bus_label=str(cfg.bus), firmware=firmware)
    return make


def report_text(result: dict[str, Any]) -> str:
    """The human summary written to report.txt (and printed at the end)."""
    lines = [f"tof-tracker selftest: {'PASSED' if result['passed'] else 'PROBLEMS FOUND'} "
             f"in {result['seconds']} s"]
    for sid, r in result["sensors"].items():
        if not r["found"] or r["error"]:
            lines.append(f"  {sid}: {r['error'] or 'not found'}")
            continue
        lines.append(f"  {sid}: boot {r['boot_s']} s, upload {r['upload_s']} s "
                     f"(effective {r['effective_bus_khz']} kHz), {r['firmware']}")
        bad = [x for x in r["ranging"] if not x["ok"]]
        lines.append(f"    ranging: {len(r['ranging']) - len(bad)} of {len(r['ranging'])} "
                     "settings clean" + "".join(
                         f"; {x['zones']} zones {x['hz']} Hz: {x['corrupt']} corrupt, "
                         f"{x['missed']} missed" for x in bad))
        if r["orientation"]:
            lines.append(f"    orientation: {r['orientation']['mounting']}")
    lines.append("Attach this folder (report.json, report.txt, recording.jsonl) to a bug "
                 "report.")
    return "\n".join(lines) + "\n"


def _selftest(args: argparse.Namespace) -> int:
    from app.selftest.hand_scene import HandScene
    from app.selftest.runner import SelftestIO, run_selftest
    from drivers.firmware import FirmwareNotFound, InvalidFirmware, load_firmware

    if args.seconds <= 0 or args.seconds > 30:
        raise CliError(f"--seconds {args.seconds:g}: must be more than 0 and at most 30")
    settings = settings_from_args(args).settings
    try:
        firmware = load_firmware(settings.firmware_path, settings.state_dir())
    except (FirmwareNotFound, InvalidFirmware) as exc:
        raise CliError(str(exc)) from None
    if firmware.warning:
        print(f"WARNING {firmware.warning}")
    out = args.out or Path(f"tof-tracker-selftest-{time.strftime('%Y%m%d-%H%M%S')}")
    hand = None
    if args.sim:
        from drivers.sim.scene import Scene

        hand = HandScene(Scene.paper_rig(lighting="dark"))
    interactive = sys.stdin.isatty() or args.sim
    def prompt(text: str) -> str:
        try:
            return input(f"> {text} ")
        except EOFError:      # --sim fed from a pipe: the simulated hand needs no Enter
            print()
            return ""

    io = SelftestIO(prompt=prompt, hand=hand.place if hand else None)
    result = run_selftest(settings, _drivers(settings, firmware, args.sim, hand), io, out,
                          hand_steps=not args.no_hand and interactive,
                          seconds_per_config=args.seconds)
    result["firmware_warning"] = firmware.warning
    (out / "report.json").write_text(json.dumps(result, indent=2) + "\n")
    text = report_text(result)
    (out / "report.txt").write_text(text)
    print(text + f"written to {out}/")
    return 0 if result["passed"] else 1
