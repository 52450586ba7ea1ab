"""The tracking pipeline the service, ``evaluate`` and the benchmarks run per frame pair.

``paper`` is the paper's estimator, raw (no background, no tracker); ``paper-program`` the
paper's published program as it ran (:mod:`tracking.paper_program`), raw too. ``best`` corrects the
frames with the calibration, learns the background online unless one was captured, runs the
``best`` estimator and then the Kalman tracker; the result's ``x_mm``/``y_mm`` are the
tracker's, ``raw_x_mm``/``raw_y_mm`` the estimator's for this frame.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from tracking import best, paper
from tracking.background import BackgroundModel
from tracking.best import BestConfig, BestEstimator
from tracking.calibration import Calibration
from tracking.frames import ZoneFrame
from tracking.geometry import Rig
from tracking.paper_program import PaperProgram
from tracking.result import TrackResult
from tracking.tracker import Tracker, TrackerConfig

ESTIMATORS = ("paper", "paper-program", "best")


class Pipeline:
    """One rig's estimator, background model and tracker."""

    def __init__(self, rig: Rig, estimator: str = "best", calibration: Calibration | None = None,
                 background: BackgroundModel | None = None, *,
                 best_config: BestConfig | None = None,
                 tracker_config: TrackerConfig | None = None,
                 learn_online: bool = True) -> None:
        self.calibration = calibration
        self.rig = calibration.apply(rig) if calibration is not None else rig
        self.background = background if background is not None else BackgroundModel()
        # A captured (or stored) model stays as it is; an empty one learns online.
        self.learn_online = learn_online and not self.background.sensors
        self._best = BestEstimator(self.rig, best_config)
        self.tracker = Tracker(tracker_config)
        self._program = PaperProgram(self.rig)
        self.estimator = ""
        self.set_estimator(estimator)

    def set_estimator(self, name: str) -> None:
        """Switch estimator (one of ``ESTIMATORS``); the tracker starts afresh."""
        if name not in ESTIMATORS:
            raise ValueError(f"unknown estimator {name!r}; choose one of {', '.join(ESTIMATORS)}")
        self.estimator = name
        self.tracker.reset()
        self._program.reset()

    def reset(self) -> None:
        """Forget the track (the background model is kept)."""
        self.tracker.reset()

    def capture_background(self, frames_list: Iterable[Mapping[str, ZoneFrame | None]]) -> None:
        """Learn the empty scene from frame pairs (replaces the online model, stops learning)."""
        self.background.capture([self._correct(f) for f in frames_list])
        self.learn_online = False

    def _correct(self, frames: Mapping[str, ZoneFrame | None]) -> dict[str, ZoneFrame | None]:
        if self.calibration is None:
            return dict(frames)
        return {k: None if f is None else self.calibration.correct_frame(f)
                for k, f in frames.items()}

    def process(self, frames: Mapping[str, ZoneFrame | None], t_s: float) -> TrackResult:
        """The position (or no target) for the newest frame of each sensor at ``t_s``."""
        frames = self._correct(frames)
        if self.estimator == "paper":
            return paper.estimate(self.rig, frames, t_s)
        if self.estimator == "paper-program":
            return self._program.estimate(frames, t_s)
        if self.learn_online:
            for frame in frames.values():
                if frame is not None:
                    self.background.observe(frame)
        hint = None
        state = self.tracker.state
        if state is not None and self.tracker.confirmed:
            dt = max(0.0, t_s - state.t_s)
            px, py, vx, vy = state.x.tolist()
            hint = (px + vx * dt, py + vy * dt)
        raw = self._best.estimate_raw(frames, self.background, hint)
        z = None if not raw.valid or raw.x_mm is None or raw.y_mm is None \
            else (raw.x_mm, raw.y_mm)
        out = self.tracker.step(t_s, z, raw.covariance_mm2, raw.sigma_mm)
        if out.state is None or not out.confirmed:
            flags = raw.flags if not raw.valid else (*raw.flags, "tentative", "no_target")
            return TrackResult.no_target(t_s, best.NAME, raw.zones, flags, raw.degraded)
        if not out.accepted and raw.valid:
            # The tracker gated this estimate out (a jump, or an outlier): report the
            # estimator's own position, flagged, while the track coasts; two agreeing jumps
            # restart the track there.
            return raw._replace(flags=(*raw.flags, "gated")).result(t_s)
        x0, x1, v0, v1 = out.state.x.tolist()
        cov = out.state.P[:2, :2].copy()
        (c00, c01), (_c10, c11) = cov.tolist()
        # Largest eigenvalue of the symmetric 2x2 position covariance (closed form).
        top = 0.5 * (c00 + c11) + math.sqrt(0.25 * (c00 - c11) ** 2 + c01 * c01)
        cov.setflags(write=False)
        flags = tuple(f for f in (*raw.flags, *out.flags) if f != "no_target")
        # Built directly (not dataclasses.replace): this runs for every frame pair.
        return TrackResult(
            t_s=t_s, estimator=best.NAME, valid=True, x_mm=x0, y_mm=x1,
            sigma_mm=math.sqrt(max(top, 0.0)), covariance_mm2=cov, vx_mm_s=v0, vy_mm_s=v1,
            degraded=raw.degraded, quality=raw.quality if raw.valid else raw.quality * 0.5,
            flags=flags, zones=raw.zones, raw_x_mm=raw.x_mm, raw_y_mm=raw.y_mm)
