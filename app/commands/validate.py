"""``tof-tracker validate``: fit the simulator's free physics to the paper's Tables 1 and 2.

Runs the stages of :mod:`app.validation.fit` (a few minutes on two cores) and prints their
residual tables, then checks the simulator's current defaults against both tables with
the real simulator and pipeline. ``--check`` runs only that last check. The evidence and
its reading are in ``docs/validation.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from app.errors import CliError

DEFAULT_TABLES = Path(__file__).resolve().parents[2] / "tests" / "data" / "paper_tables.csv"
PAPER_STD_RATIO = 23.70 / 10.59
PAPER_ERROR_RATIO = 29.39 / 4.54
"""The paper's own ratios, room over dark: Table 3 and Table 4 averages."""


def register(sub: Any) -> None:
    parser = sub.add_parser(
        "validate", help="fit the simulator to the paper's real measurements (Tables 1, 2)",
        description="Simulate the paper's experiments, run its program (estimator "
        "paper-program) and compare per-spot means and standard deviations with its "
        "Tables 1 and 2: distance convention, orientation, range excess, yaw errors, "
        "offsets, weak-return bias, noise and room light, stage by stage; then the "
        "simulator's defaults against both tables (docs/validation.md).")
    parser.add_argument("--tables", type=Path, default=DEFAULT_TABLES, metavar="CSV",
                        help="the paper's tables (default: tests/data/paper_tables.csv)")
    parser.add_argument("--check", action="store_true",
                        help="only check the current defaults against the tables")
    parser.add_argument("--quick", action="store_true",
                        help="fewer seeds and frames (a smoke run, not the evidence)")
    parser.add_argument("--seeds", type=int, default=4, metavar="N",
                        help="seeds of the final check (default 4)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=_validate)


def _validate(args: argparse.Namespace) -> int:
    from app.validation.fit import Settings, Tables

    if not args.tables.is_file():
        raise CliError(f"{args.tables}: the paper's tables are not there; pass --tables CSV "
                       "(the repository has them at tests/data/paper_tables.csv)")
    if not 1 <= args.seeds <= 50:
        raise CliError(f"--seeds {args.seeds}: must be 1-50")
    try:
        tables = Tables.load(args.tables)
    except (KeyError, ValueError) as exc:
        raise CliError(f"{args.tables}: not the paper's tables ({exc})") from None
    settings = Settings.quick() if args.quick else Settings()
    lines: list[str] = []
    payload: dict[str, Any] = {}
    started = time.monotonic()
    if not args.check:
        _fit(tables, settings, lines, payload)
    seeds = tuple(range(1, (2 if args.quick else args.seeds) + 1))
    _check(tables, seeds, lines, payload)
    payload["seconds"] = round(time.monotonic() - started, 1)
    if args.json:
        json.dump(payload, sys.stdout, default=float)
        print()
    else:
        print("\n".join(lines))
        print(f"\n({payload['seconds']:.0f} s)")
    return 0


def _fit(tables: Any, settings: Any, lines: list[str], payload: dict[str, Any]) -> None:
    from app.validation import fit, report

    orientations = fit.orientation_sweep(tables)
    best_orientation: dict[str, Any] = {}
    for o in orientations:
        best_orientation.setdefault(o.convention, o)
    lines += [*report.orientation_lines(orientations), ""]
    dark = fit.dark_fit(tables, best_orientation, settings)
    for convention, rows in dark.items():
        title = f"Stage 2: {convention}, nested models on exp2 (with noise, seeds averaged)"
        lines += [*report.fitted_lines(title, rows), ""]
    best = fit.choose(dark)
    alternatives = [best, *fit.sensitivity(best, tables, settings)]
    lines += [*report.fitted_lines("Stage 2b: the chosen model under discrete alternatives",
                                   alternatives), ""]
    noise_scale, noise_cmp = fit.noise_fit(best, tables, settings)
    lines += [f"Stage 3: noise scale {noise_scale:.2f} (RMS log std ratio over exp2's 8 "
              "cells)", *report.comparison_table(noise_cmp, ""), ""]
    room = fit.room_fit(best, noise_scale, tables, settings)
    lines += [*report.room_lines(room), ""]
    chosen = room[0]
    payload["fit"] = {
        "orientation": [{"convention": o.convention, "roll_deg": o.roll_deg,
                         "mirrored": o.mirrored, "excess_mm": o.excess_mm,
                         "rms_mean_mm": o.comparison.rms_mean_mm} for o in orientations],
        "dark": {c: [report.fitted_json(f) for f in rows] for c, rows in dark.items()},
        "best": report.fitted_json(best), "noise_scale": noise_scale,
        "room": {"ambient_kcps": chosen.ambient_kcps, "noise_gain": chosen.noise_gain,
                 "detect_snr": chosen.detect_snr, "std_log_rms": chosen.std_log_rms,
                 "swapped": report.comparison_json(chosen.swapped),
                 "as_printed": report.comparison_json(chosen.as_printed)}}
    lines += [f"Fitted: {best.world.convention}, rolls {best.world.rolls_deg}, yaw errors "
              f"{best.world.yaws_deg}, {report.params_text(best.params)}, noise x"
              f"{noise_scale:.2f}; room light {chosen.ambient_kcps:g} kcps/SPAD, noise gain "
              f"{chosen.noise_gain:g}, detection from SNR {chosen.detect_snr:g}", ""]


def _check(tables: Any, seeds: tuple[int, ...], lines: list[str],
           payload: dict[str, Any]) -> None:
    from app.validation import report
    from app.validation.check import check_defaults, percent_error
    from drivers.sim.physics import DEFAULT

    comparisons, errors = check_defaults({"exp2": tables.dark, "exp1": tables.room}, seeds)
    lines.append(f"Stage 5: the simulator's defaults (physics {DEFAULT.name}, the paper's "
                 f"rig), paper-program in the pipeline, seeds {seeds[0]}-{seeds[-1]}")
    for experiment, c in comparisons.items():
        what = "dark" if experiment == "exp2" else "room light, P3/P4 labels swapped"
        lines += [*report.comparison_table(c, f"{experiment} ({what})"), ""]
    sim_std = comparisons["exp1"].spots, comparisons["exp2"].spots
    std_ratio = (sum(sum(s.sim.std) for s in sim_std[0])
                 / sum(sum(s.sim.std) for s in sim_std[1]))
    error_ratio = errors["exp1"] / errors["exp2"]
    paper = {e: sum(percent_error(xy, v) for xy, v in tables.samples[e].items()) / 4
             for e in ("exp1", "exp2")}
    lines.append(f"Held out, room over dark: Table 3 average std {std_ratio:.2f}x (paper "
                 f"{PAPER_STD_RATIO:.2f}x), Table 4 average percent error {error_ratio:.2f}x "
                 f"(paper {PAPER_ERROR_RATIO:.2f}x as printed, {paper['exp1'] / paper['exp2']:.2f}x"
                 f" with P3/P4 swapped). Percent error, simulated / paper: dark "
                 f"{errors['exp2']:.2f} / {paper['exp2']:.2f} %, room {errors['exp1']:.2f} / "
                 f"{paper['exp1']:.2f} %")
    payload["check"] = {"seeds": list(seeds), "physics": DEFAULT.to_dict(),
                        "comparisons": {e: report.comparison_json(c)
                                        for e, c in comparisons.items()},
                        "percent_error": errors, "std_ratio_room_over_dark": std_ratio,
                        "error_ratio_room_over_dark": error_ratio}
