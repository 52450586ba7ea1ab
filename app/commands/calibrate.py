"""``tof-tracker calibrate FILE --out CAL.toml``: fit the rig from a recording at known spots.

Uses the frames whose truth line gives a position; the empty-frame stretch (truth label
null, or frames before the first truth line) teaches the background model that keeps the
frame's boards and the floor out of the fit. The rig comes from the recording's header.

Steps (``tracking.calibration``): each sensor's zone-grid orientation at the known spots,
the least-squares fit for both distance models, the fit repeated without each spot and the
estimator scored on that spot (leave one spot out), and the plausibility checks. A fit
that fails them is printed with the reasons and NOT written (exit status 2).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from app.calibration_file import write_calibration
from app.commands.evaluate import paired_steps
from app.console.progress import progress, reading
from app.errors import CliError
from drivers.recording import RecordingError, open_recording
from tracking.background import BackgroundModel
from tracking.best import BestEstimator
from tracking.calibration import (
    Calibration,
    Sample,
    check_plausible,
    choose_orientations,
    fit_calibration,
    leave_one_spot_out,
    samples_from_frames,
    with_rolls,
)
from tracking.frames import ZoneFrame
from tracking.geometry import Rig
from tracking.pipeline import Pipeline

Pairs = list[dict[str, ZoneFrame | None]]


def register(sub: Any) -> None:
    parser = sub.add_parser(
        "calibrate", help="fit orientation, range offset/scale, yaw, baseline and radius",
        description="From a recording whose truth lines mark known spots: find each sensor's "
        "zone-grid orientation, fit per-sensor range offset and scale, yaw, the baseline and "
        "the target radius by least squares for both distance models, score the fit on each "
        "spot left out of it, and print the residuals before and after. An implausible fit "
        "(baseline or radius far from the header's, residuals far above the readings' "
        "noise, spots left out far off) is refused: nothing is written and the exit status "
        "is 2. evaluate and serve take --calibration CAL.toml.")
    parser.add_argument("file", type=Path, metavar="FILE", help="recording with truth lines")
    parser.add_argument("--out", type=Path, required=True, metavar="CAL.toml",
                        help="where to write the calibration")
    parser.add_argument("--no-baseline", action="store_true",
                        help="keep the header's baseline (fit only the other parameters)")
    parser.add_argument("--no-radius", action="store_true",
                        help="keep the header's target radius")
    parser.add_argument("--every", type=int, default=5, metavar="N",
                        help="use every Nth frame pair (default 5; frames at one spot are "
                        "nearly alike)")
    parser.add_argument("--no-loso", action="store_true",
                        help="skip the leave-one-spot-out check (faster; the file then "
                        "carries no loso_error_mm)")
    parser.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    parser.set_defaults(func=_calibrate)


def _learned_rolls(rig: Rig, pairs: Sequence[tuple[float, dict[str, ZoneFrame | None]]]
                   ) -> dict[str, float]:
    """Each sensor's roll by 45 deg as the rig learner finds it over the recording's frames
    (truth lines are not read)."""
    pipeline = Pipeline(rig)
    for t_s, frames in pairs:
        pipeline.process(frames, t_s)
    learned = pipeline.learned_rig
    return {p.id: 0.0 if learned is None else learned.sensors[p.id].roll_deg
            for p in rig.sensors}


def _read(path: Path, every: int) -> tuple[Rig, list[dict[str, ZoneFrame | None]],
                                            list[ZoneFrame], list[tuple[float, float]],
                                            dict[tuple[float, float], Pairs],
                                            list[tuple[float, dict[str, ZoneFrame | None]]]]:
    """The header's rig, the empty frame pairs, the target frames with their spots, the
    frame pairs per spot and every frame pair in time order."""
    try:
        rec = open_recording(path)
    except FileNotFoundError:
        raise CliError(f"recording {path} not found") from None
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    rig = rec.header.rig("axial")
    empty: list[dict[str, ZoneFrame | None]] = []
    frames: list[ZoneFrame] = []
    spots: list[tuple[float, float]] = []
    by_spot: dict[tuple[float, float], Pairs] = {}
    pairs: list[tuple[float, dict[str, ZoneFrame | None]]] = []
    try:
        for k, step in enumerate(paired_steps(reading(rec, "reading"), rec.header.sensor_ids)):
            pairs.append((step.t_s, step.frames))
            t = step.truth
            if t is None or t.label is None or t.x_mm is None or t.y_mm is None:
                empty.append(step.frames)
                continue
            if k % every:
                continue
            spot = (float(t.x_mm), float(t.y_mm))
            by_spot.setdefault(spot, []).append(step.frames)
            for frame in step.frames.values():
                if frame is not None:
                    frames.append(frame)
                    spots.append(spot)
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    finally:
        rec.close()
    return rig, empty, frames, spots, by_spot, pairs


Estimate = Callable[[Calibration, Sequence[Mapping[str, ZoneFrame | None]]],
                    list[tuple[float, float] | None]]


def _estimator_run(rig: Rig, empty: Sequence[Mapping[str, ZoneFrame | None]]) -> Estimate:
    """``estimate(cal, pairs)`` for :func:`leave_one_spot_out`: best with the calibration,
    the background captured from the corrected empty frames, each pair fitted alone."""
    def estimate(cal: Calibration, pairs: Sequence[Mapping[str, ZoneFrame | None]]
                 ) -> list[tuple[float, float] | None]:
        def fix(pair: Mapping[str, ZoneFrame | None]) -> dict[str, ZoneFrame | None]:
            return {s: None if f is None else cal.correct_frame(f) for s, f in pair.items()}

        background = BackgroundModel()
        if empty:
            background.capture([fix(p) for p in empty])
        est = BestEstimator(cal.apply(rig), adjustment=cal.adjustment())
        out: list[tuple[float, float] | None] = []
        for pair in pairs:
            raw = est.estimate_raw(fix(pair), background if empty else None)
            out.append((raw.x_mm, raw.y_mm) if raw.valid and raw.x_mm is not None
                       and raw.y_mm is not None else None)
        return out
    return estimate


def _calibrate(args: argparse.Namespace) -> int:
    if args.every < 1:
        raise CliError(f"--every {args.every}: must be 1 or more")
    if args.out.exists() and not args.force:
        raise CliError(f"{args.out} exists; add --force to overwrite it")
    rig, empty, frames, spots, by_spot, pairs = _read(args.file, args.every)
    # A sensor rolled by 45 or 135 deg in its bracket: the rig learner finds it from the
    # frames alone (the target's diagonal band); the fit then runs on the rolled poses.
    rolls = _learned_rolls(rig, pairs)
    if any(rolls.values()):
        rig = replace(rig, sensors=tuple(replace(p, roll_deg=p.roll_deg + rolls[p.id])
                                         for p in rig.sensors))
    background = BackgroundModel()
    if empty:
        background.capture(empty)
    bg = background if empty else None
    orient = choose_orientations(rig, frames, spots, bg)
    samples = samples_from_frames(rig, frames, spots, bg, orient.orientations)
    fit_baseline, fit_radius = not args.no_baseline, not args.no_radius
    try:
        with progress(f"fitting {len(samples)} sensor frames", None):
            report = fit_calibration(rig, samples, fit_baseline=fit_baseline,
                                     fit_radius=fit_radius, orientations=orient.orientations)
    except ValueError as exc:
        raise CliError(f"{args.file}: {exc}") from None
    cal = report.calibration
    loso: dict[tuple[float, float], float] = {}
    if not args.no_loso and len(by_spot) >= 3:
        def fit(rest: Sequence[Sample]) -> Calibration:
            return fit_calibration(rig, rest, fit_baseline=fit_baseline, fit_radius=fit_radius,
                                   orientations=orient.orientations,
                                   models=(report.best_model,)).calibration
        with progress(f"leaving each of {len(by_spot)} spots out", None):
            loso = leave_one_spot_out(rig, samples, by_spot, fit, _estimator_run(rig, empty))
    loso_rms = math.sqrt(sum(v * v for v in loso.values()) / len(loso)) if loso else None
    lines = [f"{args.file}: {len(samples)} sensor frames at {len(set(spots))} known spots, "
             f"{report.n_zones} target zones"
             + "".join(f"; {sid} rolled by {r:+.0f} deg (found from the frames)"
                       for sid, r in rolls.items() if r),
             f"residual RMS before: {report.rms_before_mm:.2f} mm ({rig.distance_model} "
             f"model, header rig)",
             f"residual RMS after:  {report.rms_after_mm:.2f} mm ({report.best_model} model; "
             f"the readings' median sigma is {report.noise_mm:.1f} mm)",
             "distance model fit: " + ", ".join(f"{m} {v:.2f} mm" for m, v in
                                                report.rms_by_model_mm.items())
             + f" -> {report.best_model} fits better"]
    for sid, name in orient.orientations.items():
        scores = ", ".join(f"{k} {v:.1f}" for k, v in orient.rms_mm[sid].items())
        lines.append(f"  {sid}: zone grid {name.replace('_', ' ')} (fits "
                     f"{orient.ratio[sid]:.1f}x better than with its columns the other way; "
                     f"robust residual mm: {scores})")
    for sid, c in cal.sensors.items():
        lines.append(f"  {sid}: offset {c.offset_mm:+.1f} mm, scale {c.scale:.4f}, "
                     f"yaw {c.yaw_deg:+.2f} deg")
    if cal.baseline_mm is not None:
        lines.append(f"  baseline {cal.baseline_mm:.1f} mm (header {rig.baseline_mm:.1f})")
    radius = cal.target_radius_mm or rig.target_radius_mm
    mean_offset = sum(c.offset_mm for c in cal.sensors.values()) / max(len(cal.sensors), 1)
    lines.append(f"  target radius {radius:.1f} mm (header {rig.target_radius_mm:.1f}); "
                 f"effective radius {radius + mean_offset:.1f} mm (the offsets carry what the "
                 "target's material adds to the range)")
    if loso:
        lines.append("leave one spot out (fit without the spot, estimator on it): "
                     + ", ".join(f"({x:g}, {y:g}) {e:.1f} mm" for (x, y), e in loso.items())
                     + f"; RMS {loso_rms:.1f} mm")
    elif not args.no_loso:
        lines.append("leave one spot out: needs at least 3 spots")
    print("\n".join(lines))
    problems = check_plausible(report, rig, loso_rms)
    if problems:
        raise CliError("calibration refused, nothing written: " + "; ".join(problems))
    cal = with_rolls(replace(cal, loso_error_mm=loso_rms), rolls)
    write_calibration(args.out, cal, comments=[f"tof-tracker calibrate {args.file.name}",
                                               *lines[1:4]])
    print(f"wrote {args.out}")
    return 0
