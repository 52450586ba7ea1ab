"""The tracking pipeline the service, ``evaluate`` and the benchmarks run per frame pair.

``paper`` is the paper's estimator, raw (no background, no tracker); ``paper-program`` the
paper's published program as it ran (:mod:`tracking.paper_program`), raw too. ``best`` corrects the
frames with the calibration, learns the background online unless one was captured, runs the
``best`` estimator and then the Kalman tracker; the result's ``x_mm``/``y_mm`` are the
tracker's, ``raw_x_mm``/``raw_y_mm`` the estimator's for this frame.

A sensor whose pose says ``mirrored`` (the configuration's or the header's): without a
calibration, ``best`` and the rig learner start from ``ZoneLayout(columns_reversed=True)``
for it (:func:`tracking.layout.header_layout`), and the learner tests the orientation from
there. A calibration's orientation is absolute (the way the chip's grid runs against ST's
order, whatever the header's ``mirrored``; :func:`tracking.calibration.choose_orientations`
searched it at known spots) and stands as it is. ``paper`` and ``paper-program`` reproduce
the paper: they use the sensors' smallest distances, never a zone's direction, and ignore
``mirrored``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np
from numpy.typing import NDArray

from tracking import best, paper
from tracking.adjustment import RigAdjustment, SensorAdjustment
from tracking.background import BackgroundModel
from tracking.best import OUTLIER, USED, BestConfig, BestEstimator, FitEvidence
from tracking.calibration import Calibration
from tracking.frames import ZoneFrame
from tracking.geometry import Rig
from tracking.layout import header_layout
from tracking.paper_program import PaperProgram
from tracking.plausibility import OutputGuard, PlausibilityConfig
from tracking.result import TrackResult
from tracking.rig_learning import LearnedRig, LearnerConfig, RigLearner
from tracking.tracker import Tracker, TrackerConfig

ESTIMATORS = ("paper", "paper-program", "best")


def start_adjustment(rig: Rig, calibration: Calibration | None = None
                     ) -> RigAdjustment | None:
    """The layouts ``best`` starts from: a calibration's orientation for each sensor it
    holds, else the header's (columns reversed for a ``mirrored`` sensor); None when all
    are upright without a calibration."""
    held = calibration.adjustment() if calibration is not None else RigAdjustment()
    layouts = dict(held.sensors)
    for p in rig.sensors:
        if p.id not in layouts and p.mirrored:
            layouts[p.id] = SensorAdjustment(header_layout(True))
    if calibration is None and not layouts:
        return None
    return RigAdjustment(layouts)


def _explains(fit: FitEvidence) -> bool:
    """Whether a fit keeps more zones than it rejects: a cylinder, not a floor band or a
    board that the fit could only half explain."""
    return int(np.count_nonzero(fit.code == USED)) > int(np.count_nonzero(fit.code == OUTLIER))


class Pipeline:
    """One rig's estimator, background model and tracker."""

    def __init__(self, rig: Rig, estimator: str = "best", calibration: Calibration | None = None,
                 background: BackgroundModel | None = None, *,
                 best_config: BestConfig | None = None,
                 tracker_config: TrackerConfig | None = None,
                 learn_online: bool = True, learn_rig: bool = True,
                 learner_config: LearnerConfig | None = None,
                 plausibility: PlausibilityConfig | None = None) -> None:
        self.calibration = calibration
        self.rig = calibration.apply(rig) if calibration is not None else rig
        self.background = background if background is not None else BackgroundModel()
        # A captured (or stored) model stays as it is; an empty one learns online.
        self.learn_online = learn_online and not self.background.sensors
        self._best_config = best_config
        adjustment = start_adjustment(rig, calibration)
        self._best = BestEstimator(self.rig, best_config, adjustment)
        # The rig learner checks the rig against the scene; with a calibration the fitted
        # values stand and only the discrete checks (orientation, convention) run.
        self.learner = RigLearner(self.rig, learner_config or LearnerConfig(),
                                  learn_continuous=calibration is None,
                                  initial=adjustment) if learn_rig else None
        self.tracker = Tracker(tracker_config)
        self._ready = False
        self._ready_t_s: float | None = None
        """When the online background was first learned (None: not yet, or captured)."""
        self._pairs = 0
        self.background_every = 4
        """Frame pairs per online background update once the background is learned."""
        self._program = PaperProgram(self.rig)
        self.guard = OutputGuard(self._best.area_mm, plausibility)
        self._sys_cache: tuple[int, NDArray[np.float64]] | None = None
        self.systematic_floor_mm = 3.0
        """Sigma of the errors no model here describes (zone shapes, per-zone biases)."""
        self.legs_floor_mm = 25.0
        """... and for a person fitted as two legs (``two_legs``), what the leg model does
        not describe (the legs' swing within a frame, their shape, the torso above): on
        the fitted paper rig its positions scatter 35 mm per axis about the truth against
        a fit's sigma of 24 (within 2 sigma 0.79)."""
        self.estimator = ""
        self.set_estimator(estimator)

    def set_estimator(self, name: str) -> None:
        """Switch estimator (one of ``ESTIMATORS``); the tracker starts afresh."""
        if name not in ESTIMATORS:
            raise ValueError(f"unknown estimator {name!r}; choose one of {', '.join(ESTIMATORS)}")
        self.estimator = name
        self.tracker.reset()
        self.guard.reset()
        self._program.reset()

    def _systematic_cov(self) -> NDArray[np.float64]:
        """What the rig's uncertainty adds to every position's covariance (mm^2): the
        learner's parameters propagated (its prior before its first step), or the
        calibration's leave-one-spot-out error,
        plus a floor for what no model here describes (``systematic_floor_mm``). Unlike
        the noise, it does not average out over frames, so it is added after the tracker."""
        key = -1 if self.learner is None else self.learner.frames_seen
        if self._sys_cache is not None and self._sys_cache[0] == key:
            return self._sys_cache[1]
        floor = self.systematic_floor_mm
        if self.calibration is not None and self.calibration.loso_error_mm is not None:
            floor = math.hypot(floor, self.calibration.loso_error_mm)
        out = np.eye(2) * floor * floor
        if self.learner is not None and self.learner.learn_continuous:
            rig = self.learner.position_covariance
            if rig is None:
                # Before its first learning step the learner knows only its prior: a range
                # excess common to both sensors shifts the position by about as much.
                prior = self.learner.config.prior_excess_mm
                rig = np.eye(2) * prior * prior
            out = out + rig
        self._sys_cache = (key, out)
        return out

    def _background_ready(self) -> bool:
        if self._ready:
            return True
        self._ready = all(self.background.is_learned(p.id) for p in self.rig.sensors)
        return self._ready

    @property
    def learned_rig(self) -> LearnedRig | None:
        """What the rig learner has found (None when it is off)."""
        return None if self.learner is None else self.learner.learned

    def reset(self) -> None:
        """Forget the track (the background model is kept)."""
        self.tracker.reset()
        self.guard.reset()

    def capture_background(self, frames_list: Iterable[Mapping[str, ZoneFrame | None]]) -> None:
        """Learn the empty scene from frame pairs (replaces the online model, stops learning)."""
        self.background.capture([self._correct(f) for f in frames_list])
        self.learn_online = False

    def _correct(self, frames: Mapping[str, ZoneFrame | None]) -> dict[str, ZoneFrame | None]:
        if self.calibration is None:
            return dict(frames)
        return {k: None if f is None else self.calibration.correct_frame(f)
                for k, f in frames.items()}

    def _learn_background(self, frames: Mapping[str, ZoneFrame | None],
                          fit: FitEvidence | None) -> None:
        """Learn the empty scene online from this frame pair, except in the zones that
        explain the target just fitted (a target standing still, or there since the first
        frame, must not become background). Once the empty scene is known it changes
        slowly (a chair moved in is absorbed after minutes): every
        ``background_every``-th frame pair is enough then."""
        self._pairs += 1
        if self._background_ready() and self._pairs % self.background_every:
            return
        target = None
        if fit is not None and _explains(fit):
            # Only a fit that explains its zones is a target to protect: one that rejects
            # more zones than it keeps (a floor band seen through a roll the header does
            # not know, a board) lets them all learn, and so vanishes.
            target = (fit.code == USED) | (fit.code == OUTLIER)
        z = self.rig.resolution
        for j, p in enumerate(self.rig.sensors):
            frame = frames.get(p.id)
            if frame is not None:
                self.background.observe(frame, None if target is None
                                        else target[j * z:(j + 1) * z])

    def process(self, frames: Mapping[str, ZoneFrame | None], t_s: float) -> TrackResult:
        """The position (or no target) for the newest frame of each sensor at ``t_s``."""
        frames = self._correct(frames)
        if self.estimator == "paper":
            return paper.estimate(self.rig, frames, t_s)
        if self.estimator == "paper-program":
            return self._program.estimate(frames, t_s)
        hint = None
        state = self.tracker.state
        if state is not None and self.tracker.confirmed:
            dt = max(0.0, t_s - state.t_s)
            px, py, vx, vy = state.x.tolist()
            hint = (px + vx * dt, py + vy * dt)
        # Whether this frame pair is estimated against a learned empty scene.
        learned_scene = not self.learn_online or self._background_ready()
        raw = self._best.estimate_raw(frames, self.background, hint)
        if self.learn_online:
            self._learn_background(frames, self._best.last_fit)
        fit = self._best.last_fit
        if raw.valid and self.learn_online and not self._background_ready() and (
                "single_sensor" in raw.flags or fit is None or not _explains(fit)):
            # Until the empty scene is known, a board seen by one sensor whose zone grid
            # runs otherwise than the header says (mirrored, upside down) would pass as a
            # target, and so would the floor seen by both through a roll the header does
            # not know: only both sensors together, with a fit that keeps more zones than
            # it rejects, may report one then.
            raw = raw._replace(valid=False, x_mm=None, y_mm=None, sigma_mm=None,
                               covariance_mm2=None,
                               flags=(*raw.flags, "learning_background", "no_target"))
        if self.learner is not None and self.learner.observe(self._best, frames,
                                                             self.background, t_s):
            rig, adjustment = self.learner.learned.apply(self.rig)
            same = rig.sensors == self._best.rig.sensors and all(
                adjustment.of(p.id).layout == self._best.adjustment.of(p.id).layout
                for p in rig.sensors)
            # Only the readings' corrections changed: keep the geometry and its caches.
            previous = self._best
            self._best = self._best.with_readings(adjustment) if same \
                else BestEstimator(rig, self._best_config, adjustment)
            self._best.continue_from(previous)
        z = None if not raw.valid or raw.x_mm is None or raw.y_mm is None \
            else (raw.x_mm, raw.y_mm)
        out = self.tracker.step(t_s, z, raw.covariance_mm2, raw.sigma_mm)
        if self.learn_online and self._ready_t_s is None:
            if not learned_scene:
                # The track runs, but says nothing until the empty scene is known (the
                # floor seen by both sensors through a roll the header does not know
                # fits as a target): a target there from the first frame shows the
                # moment the scene is learned, a phantom never.
                return TrackResult.no_target(t_s, best.NAME, raw.zones,
                                             (*raw.flags, "learning_background", "no_target"),
                                             raw.degraded)
            self._ready_t_s = t_s
        if out.state is None or not out.confirmed:
            flags = raw.flags if not raw.valid else (*raw.flags, "tentative", "no_target")
            return TrackResult.no_target(t_s, best.NAME, raw.zones, flags, raw.degraded)
        if not out.accepted and raw.valid:
            # The tracker gated this estimate out (a jump, or an outlier): no position
            # while the track coasts; two agreeing jumps restart the track there.
            return TrackResult.no_target(t_s, best.NAME, raw.zones,
                                         (*raw.flags, "gated", "no_target"), raw.degraded)
        if not out.accepted and (t_s - self.tracker.last_accept_t_s
                                 > self.guard.config.coast_valid_s
                                 or self.tracker.last_accept_t_s < (self._ready_t_s or 0.0)):
            # (nor a prediction of a track nothing has confirmed since the scene was learned)
            return TrackResult.no_target(t_s, best.NAME, raw.zones,
                                         (*raw.flags, "coasting"), raw.degraded)
        x0, x1, v0, v1 = out.state.x.tolist()
        why = self.guard.reject(t_s, x0, x1)
        if why is not None:
            return TrackResult.no_target(t_s, best.NAME, raw.zones,
                                         (*(f for f in raw.flags if f != "no_target"), why,
                                          "no_target"), raw.degraded)
        systematic = self._systematic_cov()
        if "two_legs" in raw.flags:
            systematic = systematic + np.eye(2) * self.legs_floor_mm ** 2
        cov = out.state.P[:2, :2] + systematic
        (c00, c01), (_c10, c11) = cov.tolist()
        # Largest eigenvalue of the symmetric 2x2 position covariance (closed form).
        top = 0.5 * (c00 + c11) + math.sqrt(0.25 * (c00 - c11) ** 2 + c01 * c01)
        cov.setflags(write=False)
        flags = tuple(f for f in (*raw.flags, *out.flags) if f != "no_target")
        # Built directly (not dataclasses.replace): this runs for every frame pair.
        return TrackResult(
            t_s=t_s, estimator=best.NAME, valid=True, x_mm=x0, y_mm=x1,
            sigma_mm=math.sqrt(max(top, 0.0)), covariance_mm2=cov, vx_mm_s=v0, vy_mm_s=v1,
            degraded=raw.degraded,
            # The fit's quality, less when the rig itself is uncertain (20 mm sigma halves it).
            quality=(raw.quality if raw.valid else raw.quality * 0.5)
            / (1.0 + float(systematic[0, 0] + systematic[1, 1]) / 800.0),
            flags=flags, zones=raw.zones, raw_x_mm=raw.x_mm, raw_y_mm=raw.y_mm)
