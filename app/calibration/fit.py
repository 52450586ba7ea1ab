"""Fit a calibration from frames at known spots and score it, as ``tof-tracker calibrate``.

The input is what the wizard captured (or a recording's truth segments): the empty frame's
pairs, which teach the background model that keeps the boards and the floor out of the fit,
and frame pairs per known spot. The output says, per spot, how far the ``best`` estimator's
positions are from the spot before and after the calibration, and with the fit made
without that spot (leave one spot out: what the calibration does for a place it has not
seen), plus the zone residuals before and after and the fitted values.

A fit is refused (``problems``) by the same rules as ``tof-tracker calibrate``
(:func:`tracking.calibration.check_plausible`). Blocking (a few seconds of least squares):
call it from a worker thread.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tracking.background import BackgroundModel
from tracking.best import BestEstimator
from tracking.calibration import (
    Calibration,
    CalibrationReport,
    Sample,
    check_plausible,
    fit_calibration,
    samples_from_frames,
)
from tracking.frames import ZoneFrame
from tracking.geometry import Rig

Pair = Mapping[str, ZoneFrame | None]
SpotXY = tuple[float, float]
Progress = Callable[[float, str], None]

FIT_PAIRS_PER_SPOT = 10
"""Frame pairs per spot the least squares sees (evenly spread over the capture): frames at
one spot are nearly alike, so more only slow each fit (``calibrate`` takes every 5th); the
scores use every pair."""


@dataclass(frozen=True)
class SpotScore:
    """One spot's position errors (mm; None: no position at all there)."""

    xy_mm: SpotXY
    pairs: int
    before_mm: float | None
    after_mm: float | None
    left_out_mm: float | None


@dataclass(frozen=True)
class FitOutcome:
    """The fit, its scores and, when it is implausible, why (then it must not be used)."""

    report: CalibrationReport
    calibration: Calibration
    spots: tuple[SpotScore, ...]
    left_out_rms_mm: float | None
    problems: tuple[str, ...]

    @property
    def accepted(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict[str, Any]:
        r = self.report
        return {
            "accepted": self.accepted, "problems": list(self.problems),
            "rms_before_mm": _round(r.rms_before_mm), "rms_after_mm": _round(r.rms_after_mm),
            "distance_model": r.best_model,
            "rms_by_model_mm": {k: _round(v) for k, v in r.rms_by_model_mm.items()},
            "zones_fitted": r.n_zones, "left_out_rms_mm": _round(self.left_out_rms_mm),
            "spots": [{"x_mm": s.xy_mm[0], "y_mm": s.xy_mm[1], "pairs": s.pairs,
                       "error_before_mm": _round(s.before_mm),
                       "error_after_mm": _round(s.after_mm),
                       "error_left_out_mm": _round(s.left_out_mm)} for s in self.spots],
            "calibration": self.calibration.to_dict(),
        }


def _round(v: float | None, digits: int = 1) -> float | None:
    return None if v is None or not math.isfinite(v) else round(float(v), digits)


def _no_progress(_fraction: float, _message: str) -> None:
    return None


def _corrected(cal: Calibration, pair: Pair) -> dict[str, ZoneFrame | None]:
    return {s: None if f is None else cal.correct_frame(f) for s, f in pair.items()}


def spot_errors(rig: Rig, cal: Calibration, empty: Sequence[Pair],
                pairs: Sequence[Pair], spot: SpotXY) -> float | None:
    """Mean distance (mm) from ``spot`` of the ``best`` estimator's positions for ``pairs``,
    with ``cal`` applied and the background learned from the corrected ``empty`` pairs;
    None when no pair gives a position."""
    background = BackgroundModel()
    if empty:
        background.capture([_corrected(cal, p) for p in empty])
    estimator = BestEstimator(cal.apply(rig))
    errors = []
    for pair in pairs:
        raw = estimator.estimate_raw(_corrected(cal, pair), background if empty else None)
        if raw.valid and raw.x_mm is not None and raw.y_mm is not None:
            errors.append(math.hypot(raw.x_mm - spot[0], raw.y_mm - spot[1]))
    return float(np.mean(errors)) if errors else None


def _samples(rig: Rig, by_spot: Mapping[SpotXY, Sequence[Pair]],
             background: BackgroundModel | None) -> list[Sample]:
    frames: list[ZoneFrame] = []
    truth: list[tuple[float, float] | None] = []
    for spot, pairs in by_spot.items():
        step = max(1, len(pairs) // FIT_PAIRS_PER_SPOT)
        for pair in list(pairs)[::step][:FIT_PAIRS_PER_SPOT]:
            for frame in pair.values():
                if frame is not None:
                    frames.append(frame)
                    truth.append(spot)
    return samples_from_frames(rig, frames, truth, background)


def fit_spots(rig: Rig, empty: Sequence[Pair], by_spot: Mapping[SpotXY, Sequence[Pair]], *,
              fit_baseline: bool = True, fit_radius: bool = True, left_out: bool = True,
              progress: Progress = _no_progress) -> FitOutcome:
    """Fit, score each spot before/after/left out; ValueError when nothing can be fitted
    (the message says what is missing)."""
    background: BackgroundModel | None = None
    if empty:
        background = BackgroundModel()
        background.capture(list(empty))
    progress(0.05, f"fitting {sum(len(p) for p in by_spot.values())} frame pairs at "
             f"{len(by_spot)} spots")
    samples = _samples(rig, by_spot, background)
    report = fit_calibration(rig, samples, fit_baseline=fit_baseline, fit_radius=fit_radius)
    cal = report.calibration
    identity = Calibration()
    scores: list[SpotScore] = []
    left: dict[SpotXY, float] = {}
    steps = len(by_spot) * (2 if left_out and len(by_spot) >= 3 else 1)
    done = 0
    for spot, pairs in by_spot.items():
        before = spot_errors(rig, identity, empty, pairs, spot)
        after = spot_errors(rig, cal, empty, pairs, spot)
        done += 1
        progress(0.3 + 0.7 * done / steps, f"scoring spot ({spot[0]:g}, {spot[1]:g})")
        out_mm = None
        if left_out and len(by_spot) >= 3:
            rest = [s for s in samples if s.truth_xy_mm != spot]
            try:
                without = fit_calibration(rig, rest, fit_baseline=fit_baseline,
                                          fit_radius=fit_radius).calibration
            except ValueError:
                without = None
            if without is not None:
                out_mm = spot_errors(rig, without, empty, pairs, spot)
            if out_mm is not None:
                left[spot] = out_mm
            done += 1
            progress(0.3 + 0.7 * done / steps, f"spot ({spot[0]:g}, {spot[1]:g}) left out")
        scores.append(SpotScore(spot, len(pairs), before, after, out_mm))
    left_rms = math.sqrt(sum(v * v for v in left.values()) / len(left)) if left else None
    return FitOutcome(report, cal, tuple(scores), left_rms,
                      tuple(check_plausible(report, rig, left_rms)))

