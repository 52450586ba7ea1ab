"""``tof-tracker calibrate FILE --out CAL.toml``: fit the rig from a recording at known spots.

Uses the frames whose truth line gives a position; the empty-frame stretch (truth label
null, or frames before the first truth line) teaches the background model that keeps the
frame's boards and the floor out of the fit. The rig comes from the recording's header.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.calibration_file import write_calibration
from app.commands.evaluate import paired_steps
from app.console.progress import progress, reading
from app.errors import CliError
from drivers.recording import RecordingError, open_recording
from tracking.background import BackgroundModel
from tracking.calibration import fit_calibration, samples_from_frames
from tracking.frames import ZoneFrame


def register(sub: Any) -> None:
    parser = sub.add_parser(
        "calibrate", help="fit range offset/scale, yaw, baseline and target radius",
        description="Fit per-sensor range offset and scale, yaw, the baseline and the "
        "effective target radius by least squares from a recording whose truth lines mark "
        "known spots; print the residuals before and after and which distance model "
        "(axial or radial) fits better. evaluate and serve take --calibration CAL.toml.")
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
    parser.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    parser.set_defaults(func=_calibrate)


def _calibrate(args: argparse.Namespace) -> int:
    if args.every < 1:
        raise CliError(f"--every {args.every}: must be 1 or more")
    if args.out.exists() and not args.force:
        raise CliError(f"{args.out} exists; add --force to overwrite it")
    try:
        rec = open_recording(args.file)
    except FileNotFoundError:
        raise CliError(f"recording {args.file} not found") from None
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    rig = rec.header.rig()
    background = BackgroundModel()
    empty: list[dict[str, ZoneFrame | None]] = []
    frames: list[ZoneFrame] = []
    spots: list[tuple[float, float] | None] = []
    try:
        for k, step in enumerate(paired_steps(reading(rec, "reading"), rec.header.sensor_ids)):
            t = step.truth
            if t is None or t.label is None or t.x_mm is None or t.y_mm is None:
                empty.append(step.frames)
                continue
            if k % args.every:
                continue
            for frame in step.frames.values():
                if frame is not None:
                    frames.append(frame)
                    spots.append((t.x_mm, t.y_mm))
    except RecordingError as exc:
        raise CliError(str(exc)) from None
    finally:
        rec.close()
    if empty:
        background.capture(empty)
    samples = samples_from_frames(rig, frames, spots, background if empty else None)
    try:
        with progress(f"fitting {len(samples)} sensor frames", None):
            report = fit_calibration(rig, samples, fit_baseline=not args.no_baseline,
                                     fit_radius=not args.no_radius)
    except ValueError as exc:
        raise CliError(f"{args.file}: {exc}") from None
    cal = report.calibration
    lines = [f"{args.file}: {len(samples)} sensor frames at {len(set(spots))} known spots, "
             f"{report.n_zones} target zones",
             f"residual RMS before: {report.rms_before_mm:.2f} mm ({rig.distance_model} "
             f"model, header rig)",
             f"residual RMS after:  {report.rms_after_mm:.2f} mm ({report.best_model} model)",
             "distance model fit: " + ", ".join(f"{m} {v:.2f} mm" for m, v in
                                                report.rms_by_model_mm.items())
             + f" -> {report.best_model} fits better"]
    for sid, c in cal.sensors.items():
        lines.append(f"  {sid}: offset {c.offset_mm:+.1f} mm, scale {c.scale:.4f}, "
                     f"yaw {c.yaw_deg:+.2f} deg")
    if cal.baseline_mm is not None:
        lines.append(f"  baseline {cal.baseline_mm:.1f} mm (header {rig.baseline_mm:.1f})")
    if cal.target_radius_mm is not None:
        lines.append(f"  target radius {cal.target_radius_mm:.1f} mm "
                     f"(header {rig.target_radius_mm:.1f})")
    write_calibration(args.out, cal, comments=[f"tof-tracker calibrate {args.file.name}",
                                               *lines[1:4]])
    print("\n".join(lines))
    print(f"wrote {args.out}")
    return 0
