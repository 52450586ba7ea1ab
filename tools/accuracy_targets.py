"""Measure every accuracy target of issue 13 with the shipped commands, and print the table.

Run from the repository root (about half a minute per rig seed on two cores):

    python tools/accuracy_targets.py --seeds 1-10 --json runs/targets.json

For each seed it simulates, with ``tof-tracker simulate``, the seeded randomised rig
(``--rig random --rig-seed N``: orientation, pose, range, field-of-view, per-zone and noise
deviations, distance convention, target excess and radius, floor height, a person beyond
the open side; ``drivers/sim/rigs.py``) and scores with ``tof-tracker evaluate --json``:

* ``paper-dark`` at 8x8: ``best`` uncalibrated, ``paper-program`` on the same recording;
* ``best`` calibrated: ``tof-tracker calibrate`` on ``spots-dark`` (five other spots) of the
  same rig, then ``evaluate --calibration`` on ``paper-dark`` (a refused calibration counts
  as such: nothing to evaluate);
* ``walk-legs`` at 8x8, dark: a person on two legs;
* ``paper-room`` at 8x8 and ``paper-dark`` at 4x4 (targets within 1.5 times the dark 8x8 ones);
* the fitted simulator without deviations (``--rig nominal``), ``paper-dark`` 8x8.

Reported per case: mean Euclidean error, valid fraction with the target in view, share of
empty frames with a position, and the share of valid frames within 2 sigma. Truth lines are
only read by ``evaluate``'s scoring, as for every recording.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.cli import main  # noqa: E402


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def _simulate(path: Path, scenario: str, seed: int, resolution: int, rig: str,
              lighting: str | None = None) -> None:
    argv = ["simulate", str(path), "--scenario", scenario, "--seed", str(seed),
            "--resolution", str(resolution), "--rig", rig, "--rig-seed", str(seed), "--force"]
    if lighting:
        argv += ["--lighting", lighting]
    code, _out, err = _run(argv)
    if code:
        raise SystemExit(f"simulate failed: {err.strip()}")


def _evaluate(path: Path, estimator: str, calibration: Path | None = None) -> dict[str, Any]:
    argv = ["evaluate", str(path), "--estimator", estimator, "--json"]
    if calibration is not None:
        argv += ["--calibration", str(calibration)]
    code, out, err = _run(argv)
    if code:
        raise SystemExit(f"evaluate failed: {err.strip()}")
    doc = json.loads(out)
    o = doc["overall"]
    return {"mean_error_mm": o["mean_error_mm"], "valid_fraction": o["valid_fraction"],
            "empty_with_position": o.get("false_positive_fraction"),
            "sigma_coverage_2": o.get("sigma_coverage_2"), "us_per_step": o.get("us_per_step"),
            "rig": doc.get("rig", {}).get("messages")}


RUNS: tuple[tuple[str, str, int, str, str | None, tuple[str, ...]], ...] = (
    # (case, scenario, resolution, rig, lighting, estimators besides best)
    ("best", "paper-dark", 64, "random", None, ("paper-program",)),
    ("walk-legs", "walk-legs", 64, "random", "dark", ()),
    ("room", "paper-room", 64, "random", None, ("paper-program",)),
    ("4x4", "paper-dark", 16, "random", None, ("paper-program",)),
    ("fitted", "paper-dark", 64, "nominal", None, ("paper-program",)),
)
"""Each case: one recording, scored with best (named by the case) and the others (named
"<case> <estimator>", or the estimator's name for the first case)."""


def _seed_cases(seed: int, work: Path) -> dict[str, Any]:
    out: dict[str, Any] = {"seed": seed}
    for case, scenario, resolution, rig, lighting, others in RUNS:
        path = work / f"{case.replace(' ', '-')}-{seed}.jsonl"
        _simulate(path, scenario, seed, resolution, rig, lighting)
        out[case] = _evaluate(path, "best")
        for name in others:
            out[name if case == "best" else f"{case} {name}"] = _evaluate(path, name)
        if case == "best":  # calibrated on five other spots of the same rig
            spots = work / f"spots64-{seed}.jsonl"
            _simulate(spots, "spots-dark", seed, 64, "random")
            cal = work / f"cal-{seed}.toml"
            code, text, err = _run(["calibrate", str(spots), "--out", str(cal), "--force"])
            out["calibrated"] = _evaluate(path, "best", cal) if code == 0 \
                else {"refused": err.strip()}
            out["calibrate_report"] = text.strip().splitlines()
    return out


CASES = ("best", "paper-program", "calibrated", "walk-legs", "room", "room paper-program",
         "4x4", "4x4 paper-program", "fitted", "fitted paper-program")


def _summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    table: dict[str, Any] = {}
    for case in CASES:
        rows = [r[case] for r in results if case in r and "mean_error_mm" in r[case]
                and r[case]["mean_error_mm"] is not None]
        refused = sum(1 for r in results if "refused" in r.get(case, {}))
        if not rows:
            table[case] = {"n": 0, "refused": refused}
            continue
        means = [r["mean_error_mm"] for r in rows]
        cover = [r["sigma_coverage_2"] for r in rows if r.get("sigma_coverage_2") is not None]
        empty = [r["empty_with_position"] for r in rows if r["empty_with_position"] is not None]
        table[case] = {
            "n": len(rows), "refused": refused,
            "mean_error_mm": round(statistics.mean(means), 1),
            "median_of_means_mm": round(statistics.median(means), 1),
            "worst_mean_mm": round(max(means), 1),
            "valid_fraction": round(statistics.mean(r["valid_fraction"] for r in rows), 4),
            "empty_with_position": round(statistics.mean(empty), 4) if empty else None,
            "sigma_coverage_2": round(statistics.mean(cover), 3) if cover else None}
    better = [r["best"]["mean_error_mm"] <= r["paper-program"]["mean_error_mm"]
              for r in results if r["paper-program"]["mean_error_mm"] is not None]
    table["best never worse than paper-program"] = f"{sum(better)} of {len(better)} rigs " \
        "where paper-program gives positions"
    return table


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def main_cli() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1-10", help="rig seeds, e.g. 1-10 or 1,4,7")
    parser.add_argument("--json", type=Path, help="write all figures to this file")
    parser.add_argument("--keep", type=Path, help="keep the recordings in this directory")
    args = parser.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for seed in _seeds(args.seeds):
            row = _seed_cases(seed, work)
            results.append(row)
            print(json.dumps({k: (v.get("mean_error_mm") if isinstance(v, dict) else v)
                              for k, v in row.items() if k != "calibrate_report"}),
                  file=sys.stderr, flush=True)
    summary = _summary(results)
    print(json.dumps(summary, indent=2))
    if args.json is not None:
        args.json.write_text(json.dumps({"summary": summary, "rigs": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_cli())
