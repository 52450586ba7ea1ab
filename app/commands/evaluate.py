"""``tof-tracker evaluate``: the paper's Tables 3 and 4 and our error figures for a recording.

The rig comes from the recording's header (corrected by ``--calibration``), never from the
configuration. Truth lines are only used to score: the pipeline sees frames alone. Frames
are paired by time: one step each time every sensor has delivered a new frame (a sensor
whose newest frame is older than ``STALE_S`` counts as missing).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.calibration_file import load_calibration
from app.console.progress import reading
from app.errors import CliError
from drivers.recording import RecordingError, Truth, open_recording
from tracking.frames import ZoneFrame
from tracking.metrics import Estimate, Summary, summarize
from tracking.pipeline import ESTIMATORS, Pipeline

STALE_S = 0.5
"""A sensor's newest frame older than this (s) is treated as missing at a step."""


@dataclass(frozen=True)
class Step:
    """One frame pair and the truth holding at its time (None: no truth line yet)."""

    t_s: float
    frames: dict[str, ZoneFrame | None]
    truth: Truth | None


def paired_steps(items: Iterable[ZoneFrame | Truth], sensor_ids: tuple[str, ...]
                 ) -> Iterator[Step]:
    """Group a recording's items into steps (newest frame of each sensor)."""
    latest: dict[str, ZoneFrame] = {}
    pending: set[str] = set()
    truth: Truth | None = None
    wanted = set(sensor_ids)

    def emit() -> Step:
        t = max(latest[s].t_s for s in pending)
        frames: dict[str, ZoneFrame | None] = {
            s: (f if (f := latest.get(s)) is not None and t - f.t_s <= STALE_S else None)
            for s in sensor_ids}
        pending.clear()
        return Step(t, frames, truth)

    for item in items:
        if isinstance(item, Truth):
            if pending:
                yield emit()
            truth = item
            continue
        if item.sensor_id not in wanted:
            continue
        if item.sensor_id in pending:  # the other sensor is silent: do not wait for it
            yield emit()
        latest[item.sensor_id] = item
        pending.add(item.sensor_id)
        if pending >= wanted:
            yield emit()
    if pending:
        yield emit()


@dataclass
class RunResult:
    """Estimates of a recording run, plus counts for the report."""

    estimates: list[Estimate] = field(default_factory=list)
    steps: int = 0
    empty_steps: int = 0
    false_positives: int = 0
    seconds_per_step: float = 0.0
    header: Any = None


def run_recording(path: Path, estimator: str, calibration_path: Path | None) -> RunResult:
    """Run the pipeline over a recording and pair each estimate with the truth."""
    calibration = load_calibration(calibration_path) if calibration_path else None
    try:
        rec = open_recording(path)
    except FileNotFoundError:
        raise CliError(f"recording {path} not found") from None
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    out = RunResult(header=rec.header)
    try:
        pipeline = Pipeline(rec.header.rig(), estimator=estimator, calibration=calibration)
    except ValueError as exc:
        raise CliError(f"{path}: {exc}") from None
    spent = 0.0
    try:
        for step in paired_steps(reading(rec, "evaluating"), rec.header.sensor_ids):
            start = time.perf_counter()
            result = pipeline.process(step.frames, step.t_s)
            spent += time.perf_counter() - start
            out.steps += 1
            truth = step.truth
            if truth is None or truth.label is None or truth.x_mm is None or truth.y_mm is None:
                out.empty_steps += 1
                out.false_positives += int(result.valid)
                continue
            out.estimates.append(Estimate(truth.label, truth.x_mm, truth.y_mm,
                                          result.x_mm if result.valid else None,
                                          result.y_mm if result.valid else None))
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    except ValueError as exc:
        raise CliError(f"{path}: {exc}") from None
    finally:
        rec.close()
    out.seconds_per_step = spent / max(out.steps, 1)
    return out


def read_estimates(path: Path, experiment: str | None) -> list[Estimate]:
    """An estimates table (contracts.md), optionally with a leading ``experiment`` column."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except FileNotFoundError:
        raise CliError(f"estimates table {path} not found") from None
    except OSError as exc:
        raise CliError(f"cannot read {path}: {exc.strerror or exc}") from None
    needed = ("label", "truth_x_mm", "truth_y_mm", "x_mm", "y_mm")
    if not rows or any(k not in rows[0] for k in needed):
        raise CliError(f"{path}: need a header {','.join(needed)} and at least one row")
    if "experiment" in rows[0]:
        names = sorted({r["experiment"] for r in rows})
        if experiment is None and len(names) > 1:
            raise CliError(f"{path} holds experiments {', '.join(names)}; choose one with "
                           "--experiment NAME")
        if experiment is not None:
            if experiment not in names:
                raise CliError(f"{path}: no experiment {experiment!r}; it has "
                               f"{', '.join(names)}")
            rows = [r for r in rows if r["experiment"] == experiment]
    elif experiment is not None:
        raise CliError(f"{path} has no experiment column; drop --experiment")
    out = []
    for i, row in enumerate(rows, start=2):
        try:
            x = row["x_mm"].strip()
            y = row["y_mm"].strip()
            out.append(Estimate(row["label"], float(row["truth_x_mm"]), float(row["truth_y_mm"]),
                                float(x) if x else None, float(y) if y else None))
        except (TypeError, ValueError):
            raise CliError(f"{path} line {i}: truth_x_mm, truth_y_mm, x_mm and y_mm must be "
                           "numbers (x_mm/y_mm empty for no estimate)") from None
    return out


def write_estimates(path: Path, estimates: list[Estimate]) -> None:
    """The estimates as a contracts.md table (empty x/y for "no target")."""
    try:
        with path.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["label", "truth_x_mm", "truth_y_mm", "x_mm", "y_mm"])
            for e in estimates:
                w.writerow([e.label, f"{e.truth_x_mm:g}", f"{e.truth_y_mm:g}",
                            "" if e.x_mm is None else f"{e.x_mm:.1f}",
                            "" if e.y_mm is None else f"{e.y_mm:.1f}"])
    except OSError as exc:
        raise CliError(f"cannot write {path}: {exc.strerror or exc}") from None


def _fmt(v: float | None, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def format_tables(summary: Summary, estimator: str, source: str) -> str:
    """The paper's Table 3 and Table 4 layout, then per-position and overall errors."""
    lines = [f"{source}: estimator {estimator}", ""]
    heads = [f"{p.label} {axis}" for p in summary.positions for axis in ("x", "y")]
    width = max(9, *(len(h) + 1 for h in heads))
    head = "".ljust(22) + "".join(h.rjust(width) for h in heads) + "Average".rjust(10)

    def row(name: str, cells: list[float | None], avg: float | None, pct: bool) -> str:
        suffix = "%" if pct else ""
        text = "".join((_fmt(c) + suffix if c is not None else "-").rjust(width) for c in cells)
        return name.ljust(22) + text + ((_fmt(avg) + suffix) if avg is not None
                                        else "-").rjust(10)

    std = [v for p in summary.positions for v in (p.std_mm or (None, None))]
    mape = [v for p in summary.positions for v in (p.mape_pct or (None, None))]
    lines += ["Table 3. Standard deviation (mm, population)", head,
              row("std", std, summary.std_avg_mm, False), "",
              "Table 4. Percent error (mean |value - actual| / actual)", head,
              row("error", mape, summary.mape_avg_pct, True), "",
              "Euclidean error (mm)",
              "position".ljust(10) + "truth".rjust(14) + "n".rjust(7) + "mean".rjust(16)
              + "mean err".rjust(10) + "rmse".rjust(9) + "p95".rjust(9)]
    for p in summary.positions:
        truth = f"({p.truth_mm[0]:g}, {p.truth_mm[1]:g})"
        mean = "-" if p.mean_mm is None else f"({p.mean_mm[0]:.0f}, {p.mean_mm[1]:.0f})"
        lines.append(p.label.ljust(10) + truth.rjust(14) + f"{p.n}/{p.n_total}".rjust(7)
                     + mean.rjust(16) + _fmt(p.mean_error_mm, ".1f").rjust(10)
                     + _fmt(p.rmse_mm, ".1f").rjust(9) + _fmt(p.p95_error_mm, ".1f").rjust(9))
    lines += ["", f"overall: mean error {_fmt(summary.mean_error_mm, '.1f')} mm, RMSE "
              f"{_fmt(summary.rmse_mm, '.1f')} mm, p95 {_fmt(summary.p95_error_mm, '.1f')} mm, "
              f"valid {summary.valid_fraction:.1%} of frames with the target in the frame"]
    return "\n".join(lines)


def plot_scatter(path: Path, estimates: list[Estimate], title: str) -> None:
    """The paper's Figure 3/4 style: estimates as dots, actual positions as black squares."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise CliError("--plot needs matplotlib: pip install 'tof-tracker[plot]'") from None
    fig, ax = plt.subplots(figsize=(6, 6))
    labels = list(dict.fromkeys(e.label for e in estimates))
    for i, label in enumerate(labels):
        group = [e for e in estimates if e.label == label]
        color = f"C{i % 10}"
        xs = [e.x_mm for e in group if e.x_mm is not None]
        ys = [e.y_mm for e in group if e.y_mm is not None]
        ax.scatter(xs, ys, s=8, color=color, alpha=0.6, label=label)
        ax.scatter([group[0].truth_x_mm], [group[0].truth_y_mm], marker="s", s=90,
                   facecolors="none", edgecolors="black", linewidths=2, zorder=3)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.legend()
    try:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    except OSError as exc:
        raise CliError(f"cannot write plot {path}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)


def register(sub: Any) -> None:
    parser = sub.add_parser(
        "evaluate", help="score an estimator on a recording with truth (paper's Tables 3/4)",
        description="Run the tracking on a recording (rig from its header) and print the "
        "paper's Table 3 (population std per position and axis), Table 4 (percent error), "
        "mean/RMSE/p95 Euclidean error and the valid fraction. With --estimates CSV the "
        "same tables are computed from an estimates table instead.")
    parser.add_argument("file", type=Path, nargs="?", metavar="FILE",
                        help="recording (*.jsonl or *.jsonl.gz) with truth lines")
    parser.add_argument("--estimator", choices=ESTIMATORS, default="best",
                        help="estimator to run (default best)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--estimates", type=Path, metavar="CSV",
                        help="score this estimates table instead of running a recording")
    parser.add_argument("--experiment", metavar="NAME",
                        help="with --estimates: the experiment column's value to score")
    parser.add_argument("--write-estimates", type=Path, metavar="CSV",
                        help="also write the recording's estimates as a table")
    parser.add_argument("--calibration", type=Path, metavar="CAL.toml",
                        help="correct the recording's rig with this calibration")
    parser.add_argument("--plot", type=Path, metavar="FILE.png",
                        help="draw estimates and actual positions (needs matplotlib)")
    parser.set_defaults(func=_evaluate)


def _evaluate(args: argparse.Namespace) -> int:
    if args.estimates is not None and args.file is not None:
        raise CliError("give either a recording FILE or --estimates CSV, not both")
    extra: dict[str, Any] = {}
    if args.estimates is not None:
        estimates = read_estimates(args.estimates, args.experiment)
        source = str(args.estimates)
        estimator = "table"
    elif args.file is not None:
        if args.experiment is not None:
            raise CliError("--experiment only applies with --estimates CSV")
        run = run_recording(args.file, args.estimator, args.calibration)
        estimates = run.estimates
        source = str(args.file)
        estimator = args.estimator
        extra = {"steps": run.steps, "steps_without_target": run.empty_steps,
                 "false_positive_fraction": (round(run.false_positives / run.empty_steps, 4)
                                             if run.empty_steps else None),
                 "us_per_step": round(run.seconds_per_step * 1e6, 1),
                 "resolution": run.header.resolution}
        if args.write_estimates is not None:
            write_estimates(args.write_estimates, estimates)
    else:
        raise CliError("give a recording FILE (or --estimates CSV); see --help")
    if not estimates:
        raise CliError(f"{source}: no frames with a labelled target position to score; the "
                       "recording needs truth lines with x_mm and y_mm")
    summary = summarize(estimates)
    if args.plot is not None:
        plot_scatter(args.plot, estimates, f"{Path(source).name}: {estimator}")
    if args.json:
        result = summary.to_dict()
        overall = dict(result["overall"])  # type: ignore[call-overload]
        overall.update(extra)
        payload = {"estimator": estimator, "source": source, **result, "overall": overall}
        json.dump(payload, sys.stdout)
        print()
    else:
        print(format_tables(summary, estimator, source))
        if extra:
            fp = extra["false_positive_fraction"]
            print(f"{extra['steps']} steps, {extra['steps_without_target']} without a target"
                  + ("" if fp is None else f" (reported a position in {fp:.1%})")
                  + f", {extra['us_per_step']:.0f} us per step")
    return 0
