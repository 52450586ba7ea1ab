"""``tof-tracker simulate OUT --scenario NAME``: write a recording from the simulated rig.

Frames of both sensors at the ranging rate plus truth lines, as fast as the simulator runs
(no real-time pacing). The physics lives in ``drivers/sim/scene.py``; scenarios in
``drivers/sim/scenarios.py``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from app.config import RANGING_HZ_LIMITS
from app.console.progress import progress
from app.errors import EXIT_INTERRUPTED, CliError

MAX_SECONDS = 24 * 3600.0


def register(sub: Any) -> None:
    from drivers.sim.scenarios import SCENARIOS
    from drivers.sim.scene import LIGHTINGS, TARGET_ORDERS

    parser = sub.add_parser(
        "simulate", help="write a recording (with truth) from the simulated rig",
        description="Simulate the paper's rig and write a recording (.jsonl or .jsonl.gz) "
        "with frames of both sensors at the ranging rate and ground-truth lines. Scenarios: "
        + ", ".join(SCENARIOS) + ".")
    parser.add_argument("out", type=Path, metavar="OUT", help="output file, .jsonl or .jsonl.gz")
    parser.add_argument("--scenario", required=True, metavar="NAME",
                        help="one of: " + ", ".join(SCENARIOS))
    parser.add_argument("--seconds", type=float, metavar="S",
                        help="length of the recording (default: the scenario's own length)")
    parser.add_argument("--seed", type=int, default=0, metavar="N",
                        help="noise seed (same seed, same frames; default 0)")
    parser.add_argument("--resolution", default="16", metavar="16|64",
                        help="zones per sensor: 16 (4x4, default) or 64 (8x8)")
    parser.add_argument("--hz", "--ranging-hz", dest="hz", type=float, default=None, metavar="F",
                        help="ranging rate (default 15; 1-60 at 4x4, 1-15 at 8x8)")
    parser.add_argument("--lighting", default=None, metavar="|".join(LIGHTINGS),
                        help="override the scenario's lighting preset")
    parser.add_argument("--target-order", default="strongest",
                        metavar="|".join(TARGET_ORDERS),
                        help="which peak a zone reports (ULD default: strongest)")
    add_rig_arguments(parser)
    parser.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    parser.set_defaults(func=_simulate)


def add_rig_arguments(parser: Any) -> None:
    """``--rig``, ``--rig-seed``, ``--physics``, ``--extra`` and ``--imperfect`` (simulate and
    record --sim): how the simulated world departs from the header's nominal rig."""
    from drivers.sim.physics import PRESETS
    from drivers.sim.rigs import EXTRAS, RIG_KINDS

    parser.add_argument("--rig", default="nominal", metavar="|".join(RIG_KINDS),
                        help="deviations from the header's rig that no estimator is told: "
                        "nominal (none), imperfect (small mounting/range errors), random "
                        "(everything of docs/validation.md, drawn from --rig-seed)")
    parser.add_argument("--rig-seed", type=int, default=None, metavar="N",
                        help="seed of the deviations (default: --seed)")
    parser.add_argument("--physics", default=None, metavar="|".join(PRESETS),
                        help="the simulator's free physics: fitted to the paper's tables "
                        "(default) or ideal (what the best estimator's model assumes)")
    parser.add_argument("--extra", action="append", default=[], metavar="|".join(EXTRAS),
                        help="add a person: outside (beyond the open side) or second-person "
                        "(walking through the frame, unlabelled); repeatable")
    parser.add_argument("--imperfect", action="store_true", help="same as --rig imperfect")


def rig_options(args: argparse.Namespace) -> dict[str, Any]:
    """make_scenario keyword arguments from :func:`add_rig_arguments`' options (checked)."""
    from drivers.sim.physics import PRESETS
    from drivers.sim.rigs import EXTRAS, RIG_KINDS

    check_choice("--rig", args.rig, RIG_KINDS)
    check_choice("--physics", args.physics, tuple(PRESETS))
    for extra in args.extra:
        check_choice("--extra", extra, EXTRAS)
    if args.imperfect and args.rig not in ("nominal", "imperfect"):
        raise CliError(f"--imperfect and --rig {args.rig}: choose one")
    if args.rig_seed is not None and args.rig_seed < 0:
        raise CliError(f"--rig-seed {args.rig_seed}: must be 0 or more")
    return {"rig": "imperfect" if args.imperfect else args.rig, "rig_seed": args.rig_seed,
            "physics": args.physics, "extras": tuple(args.extra)}


def parse_resolution(value: str | int) -> int:
    """16/64 or 4x4/8x8 -> zone count; CliError otherwise."""
    text = str(value).strip().lower()
    if text in {"16", "4x4"}:
        return 16
    if text in {"64", "8x8"}:
        return 64
    raise CliError(f"--resolution {value}: must be 16 (4x4) or 64 (8x8)")


def check_hz(hz: float, resolution: int) -> float:
    """The ranging rate, refused outside the chip's limits for this zone count."""
    low, high = RANGING_HZ_LIMITS[resolution]
    if not math.isfinite(hz) or not low <= hz <= high:
        grid = "4x4" if resolution == 16 else "8x8"
        raise CliError(f"--hz {hz:g}: at resolution {resolution} ({grid}) the chip allows "
                       f"{low}-{high} Hz")
    return hz


def check_seconds(seconds: float | None) -> None:
    if seconds is not None and (not math.isfinite(seconds) or not 0 < seconds <= MAX_SECONDS):
        raise CliError(f"--seconds {seconds:g}: must be more than 0 and at most "
                       f"{MAX_SECONDS:g} (24 h)")


def check_out(out: Path, force: bool) -> None:
    """OUT must be a .jsonl(.gz) path in an existing directory, not clobbered by accident."""
    name = out.name
    if not (name.endswith(".jsonl") or name.endswith(".jsonl.gz")):
        raise CliError(f"{out}: the file name must end in .jsonl or .jsonl.gz")
    if out.is_dir():
        raise CliError(f"{out}: is a directory; give a file name")
    if not out.parent.is_dir():
        raise CliError(f"{out}: directory {out.parent} does not exist; create it first")
    if out.exists() and not force:
        raise CliError(f"{out}: exists; pass --force to overwrite it")


def check_choice(flag: str, value: str | None, allowed: tuple[str, ...]) -> None:
    if value is not None and value not in allowed:
        raise CliError(f"{flag} {value}: must be one of {', '.join(allowed)}")


def _simulate(args: argparse.Namespace) -> int:
    from drivers.recording import RecordingHeader, RecordingWriter
    from drivers.sim.scenarios import SCENARIOS, make_scenario
    from drivers.sim.scene import LIGHTINGS, TARGET_ORDERS

    check_choice("--scenario", args.scenario, SCENARIOS)
    check_choice("--lighting", args.lighting, LIGHTINGS)
    check_choice("--target-order", args.target_order, TARGET_ORDERS)
    resolution = parse_resolution(args.resolution)
    hz = check_hz(15.0 if args.hz is None else args.hz, resolution)
    check_seconds(args.seconds)
    if args.seed < 0:
        raise CliError(f"--seed {args.seed}: must be 0 or more")
    check_out(args.out, args.force)
    scen = make_scenario(args.scenario, seed=args.seed, resolution=resolution, ranging_hz=hz,
                         lighting=args.lighting, target_order=args.target_order,
                         **rig_options(args))
    rig = scen.scene.rig
    header = RecordingHeader.from_rig(scen.nominal_rig(), hz, scen.meta)
    seconds = scen.duration_s if args.seconds is None else args.seconds
    try:
        with progress(f"simulating {args.scenario}", seconds, unit="s") as bar, \
                RecordingWriter(args.out, header) as writer:
            for item in scen.items(seconds):
                writer.item(item)
                bar.update(item.t_s)
    except OSError as exc:
        raise CliError(f"{args.out}: cannot write: {exc.strerror or exc}") from None
    except KeyboardInterrupt:
        args.out.unlink(missing_ok=True)
        raise CliError(f"interrupted; removed the unfinished {args.out}",
                       exit_code=EXIT_INTERRUPTED) from None
    print(f"{args.out}: {writer.frames_written} frames ({len(rig.sensors)} sensors, "
          f"{resolution} zones, {hz:g} Hz, {seconds:g} s) and {writer.truths_written} truth "
          f"lines; scenario {args.scenario}, lighting {scen.meta['lighting']}, seed {args.seed}, "
          f"rig {scen.meta['sim_truth']['rig']}, physics {scen.scene.physics.name}")
    return 0
