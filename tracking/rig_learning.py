"""Learning the rig from the scene: what the header does not say, found without known spots.

``best`` gets the rig the configuration (or a recording's header) states, and nothing else.
A real rig differs from it: a sensor is mounted upside down or its image is mirrored, it
looks a degree or two off its nominal yaw, it is pitched, its field of view is not quite
60 deg, it reports distances along the ray instead of the axis, and the target's fabric or
foam lets the light in so that the chip reads it beyond its surface. :class:`RigLearner`
finds these from the frames alone, while the pipeline tracks, and says what it found in
words (:meth:`LearnedRig.messages`).

Discrete questions, each decided when one answer fits several times
(:attr:`LearnerConfig.ratio`) better than the others:

* **Rows** (which way is up): from the learned background. The floor is a large surface
  below the sensors; the zones that look down at it return it, while the zones that look
  up see nothing within range (a ceiling is 1.5-2 m farther). Floor returns in the top
  rows and none in the bottom ones mean the rows run upside down; until the column test
  has seen the target, the columns are taken reversed too (a sensor upside down).
* **Columns** (mirrored or not): from the target, seen by both sensors. Each sensor alone
  gives the target's range and bearing (a single-sensor fit); a grid whose columns run the
  other way puts it at the mirror image about the sensor's optical axis. Of the four
  readings (each sensor as it is or mirrored) the true one is where the two sensors agree.
  A target on a sensor's axis says nothing about it; a target 10 deg off it separates the
  two answers by a sixth of its range.
* **Roll by 45 or 90 deg**: the target (a vertical cylinder) shows as a vertical band of
  zones in an upright sensor; the principal axis of the band's zones gives the roll.
* **Distance convention**: axial and radial readings differ by up to 12 % at the edge of
  the field of view; the continuous parameter ``convention_mix`` below measures where the
  data lie between the two, and the two ends are compared by their residuals.

Continuous parameters, per sensor: the target's range excess (the effective radius is the
radius minus it), yaw offset, pitch, field-of-view scale; shared: the convention mix; the
readings' noise over their reported sigma. They are fitted by Gauss-Newton over many frames
with the target's positions unknown (variable projection): for each frame the estimator's
own fit gives the residuals and their Jacobian by the axis position; the derivatives by the
rig parameters follow from that Jacobian (a yaw turns the target about the sensor, a range
excess shifts every target zone's reading), the position is eliminated (Schur complement),
and the information of frames at different spots adds up to determine the rig. Every
:attr:`LearnerConfig.batch_frames` frames one damped step is taken from the accumulated
information (an iterated, forgetting least squares); a Gaussian prior around the header's
values (:attr:`LearnerConfig.prior_sigma`) keeps what the frames cannot tell where the
header put it. The cost is a few small matrix products per learning frame (one frame every
:attr:`LearnerConfig.min_interval_s`), plus two single-sensor fits per frame while the
column question is open.

Nothing here reads a truth line: a learner sees frames, the estimator's fits and the
background model, exactly what runs on a real Pi.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracking.adjustment import RigAdjustment, SensorAdjustment
from tracking.background import BackgroundModel
from tracking.best import OUTLIER, USED, BestEstimator, FitEvidence
from tracking.frame_reservoir import FrameReservoir
from tracking.frames import ZoneFrame
from tracking.geometry import FOV_DEG, Rig, grid_size, local_axial_rays, rotation_matrix
from tracking.layout import MEANING, UPRIGHT, ZoneLayout, advice, header_setting

FloatArray = NDArray[np.float64]

_DEG = math.pi / 180.0
PER_SENSOR = ("excess_mm", "yaw_deg", "pitch_deg")
"""The continuous parameters of each sensor, in the order of the parameter vector; the
vector ends with the shared ``convention_mix``."""
_EXCESS, _YAW, _PITCH = range(3)
_K = len(PER_SENSOR)
_MIX, _BIAS = -2, -1
"""The shared parameters at the end of the vector: the convention mix and the sigma bias
(weak returns read long by this many of their reported sigmas)."""


@dataclass(frozen=True)
class LearnerConfig:
    """Knobs of :class:`RigLearner` (defaults suit the paper's rig at 15 Hz)."""

    min_interval_s: float = 0.3
    """A frame pair is used for learning at most this often (frames closer in time carry
    nearly the same information and cost time)."""
    batch_frames: int = 6
    """Frames per Gauss-Newton step of the continuous parameters."""
    forget: float = 0.9
    """Share of the accumulated information kept at each step (the rest returns to the
    prior): the target's spots change, old linearisations age."""
    uncertainty_inflation: float = 2.0
    """Factor on the parameters' posterior standard deviations when they are propagated to
    a position's sigma: the frames' model errors are correlated, the posterior from them
    is narrower than the parameters' real errors (measured on randomised rigs,
    README Accuracy)."""
    frame_weight: float = 0.2
    """Weight of one frame's information: frames at one spot share their model errors
    (the residual patterns repeat frame after frame), so five of them count as one."""
    prior_excess_mm: float = 80.0
    """Prior standard deviation of the range excess the sensors share (the target's
    material: the same for both)."""
    prior_excess_difference_mm: float = 15.0
    """... and of how much it differs between the sensors (chip to chip). One target seen
    by two sensors determines the shared part to a few millimetres, but a difference
    between the sensors trades against their yaws (each sensor's bearing is only known to
    about a degree from 7.5-15 deg zones), so this prior keeps it small unless the data
    insist; ``tof-tracker calibrate`` measures it at known spots."""
    prior_sigma: tuple[float, float, float] = (2.0, 3.0, 1.0)
    prior_sigma_bias: float = 2.5
    """Prior standard deviation of the sigma bias (the simulator's fit to the paper's
    tables found 3.7; a chip that locates weak pulses without bias reads 0)."""
    """Prior standard deviations of yaw (deg), pitch (deg) and the convention mix around
    the header's values (as stated, 0, 0): a hand-built rig's brackets hold the yaw to
    a degree or two."""
    max_step: tuple[float, float, float, float] = (40.0, 1.5, 1.5, 0.5)
    """Largest change of excess (mm), yaw, pitch (deg) and mix per step."""
    bounds: tuple[tuple[float, float], ...] = ((-150.0, 150.0), (-15.0, 15.0),
                                               (-12.0, 12.0), (-0.5, 1.5))
    """Limits of excess (mm), yaw (deg), pitch (deg) and the mix."""
    min_zones: int = 3
    """Zones of each sensor the fit must keep for the frame to teach anything (at 8x8;
    a 4x4 sensor sees the target in a zone or two per row: ``min_zones_4x4``)."""
    min_zones_4x4: int = 2
    ratio: float = 4.0
    """A discrete answer is taken when it fits this many times better than the others."""
    mirror_min_frames: int = 4
    """Informative frames (the target off the sensor's axis, so that its mirror image lies
    at least ``mirror_min_separation_mm`` away) before the column test decides."""
    mirror_min_separation_mm: float = 80.0
    mirror_min_angle: float = 0.2
    """... and at least this share of its range (the target ~6 deg or more off the axis:
    beyond what yaw errors alone move it)."""
    flip_ratio: float = 6.0
    """A sensor's columns are reversed only when that fits this many times better (a
    mirrored or upside-down sensor is the exception; keeping the header's is cheap when
    the test is unsure: the target is then near the sensor's axis)."""
    mirror_interval_s: float = 0.4
    """The column test takes a frame at most this often (two single-sensor fits each)."""
    bootstrap_frames: int = 3
    """Frames (at least ``bootstrap_interval_s`` apart) fitted on the grid of excesses
    that gives the first guess (:meth:`RigLearner._bootstrap`)."""
    bootstrap_interval_s: float = 0.3
    bootstrap_fits_per_frame: int = 1
    """Grid points (each a fit of the stored frames) evaluated per frame pair: the
    bootstrap spreads over a second or two instead of holding the processor for tens of
    milliseconds while the sensors' reading threads wait."""
    bootstrap_excess_mm: tuple[float, float, float] = (-30.0, 110.0, 28.0)
    """The coarse grid of shared range excesses: first, last, step (mm)."""
    mirror_max_frames: int = 30
    mirror_max_samples: int = 60
    """The column test stops after this many frames in all (each costs two single-sensor
    fits): a sensor still undecided then keeps the header's columns."""
    """A sensor's column test gives up (keeping the header's columns) after this many
    informative frames without a clear answer."""
    silhouette_interval_s: float = 0.2
    """The silhouette test classifies a frame pair at most this often (its frames are
    nearly alike closer in time; 0.1 s took a rolled sensor's band from too few looks at
    one spot, 0.3 s kept the target unseen a second longer: randomised rigs 32.1 -> 27.4 mm
    at 0.2)."""
    silhouette_min_frames: int = 8
    silhouette_min_zones: int = 6
    silhouette_depth_mm: float = 150.0
    floor_quarter: float = 0.25
    """Share of the rows at the top and at the bottom compared by the floor test."""
    near_factor: float = 1.5
    """A background return nearer than this many baselines is a near surface (the floor,
    the frame's boards), not a far wall."""
    batch_refine: bool = True
    """Take the continuous parameters from batch refinements over stored frames
    (:meth:`RigLearner._refine`) instead of the online steps. The online steps mix
    linearisations made at different rig values and forget the spots the target left;
    on the paper's fitted rig they stopped 25 mm off where a batch over the same frames
    comes within 7 mm (README Accuracy)."""
    refine_at_4x4: bool = False
    """At 4x4 a zone or two per row sees the target: over a few dozen frames the range
    excess trades against the pitch there, and the refinement made the learned excess
    and the positions worse (a test shows it); the online steps keep it."""
    refine_capacity: int = 64
    """Frame pairs the refinement keeps (:class:`tracking.frame_reservoir.FrameReservoir`),
    spread over the places the target has been ..."""
    refine_per_place: int = 16
    """... at most this many per 120 mm cell (the newest)."""
    refine_min_frames: int = 8
    """Stored frames before the first refinement ..."""
    refine_min_spread_mm: float = 250.0
    """... and how far apart the places they were seen at must lie: at one spot a range
    excess that differs between the sensors trades against their yaws, the refinement
    would follow noise along that valley. Until then the online steps (near the prior)
    stand."""
    refine_every: int = 12
    """New stored frames that start another refinement (sooner when the target reaches a
    place not seen before; twice as rarely per quiet refinement, down to an eighth)."""
    refine_evaluations: int = 4
    """Parameter sets scored per refinement (the current one, then Gauss-Newton steps,
    halved when uphill), each refitting every stored frame."""
    refine_fits_per_frame: int = 2
    """Stored frames refitted per frame pair: a refinement spreads over a few seconds
    instead of holding the processor while the sensors' reading threads wait."""
    refine_frame_weight: float = 0.5
    """Weight of one stored frame in the refinement's solution (the covariance keeps
    :attr:`frame_weight`: frames at one spot share their model errors)."""
    refine_pitch: bool = False
    """Pitch stays with the online steps: in the refinements it ran to its 12 deg
    bound on randomised rigs (trading against the excess through the rolled zones'
    elevations) and told the user to set it; held, rigs 1 and 3 went 28 -> 21 and 58 ->
    44 mm."""
    refine_mix: bool = True
    """The refinements own the convention mix too: the bootstrap decides it from a few
    frames at the first spot, where it trades against the excess; the online steps left
    a radial rig (randomised rig 2) at mix 0.04 with a 40 mm too large excess and 50 mm
    errors, refined it goes to 0.85 and 23 mm (rigs 1-6: 42.1 -> 39.9 mm)."""
    refine_sigma_bias_sd: float = 0.5
    """The refinement moves the sigma bias from the online steps' value only this far
    (prior sd): over a few dozen frames it trades against the range excess (weak returns
    are the target's edges, where the zone model is least exact)."""


@dataclass(frozen=True)
class LearnedSensor:
    """What the learner believes about one sensor (offsets from the header's pose)."""

    layout: ZoneLayout = UPRIGHT
    roll_deg: float = 0.0
    excess_mm: float = 0.0
    yaw_offset_deg: float = 0.0
    pitch_deg: float = 0.0
    noise_factor: float = 1.0
    sigma: tuple[float, float, float] = (math.inf,) * 3
    """Standard deviations of excess, yaw and pitch (inf: not learned)."""


@dataclass(frozen=True)
class LearnedRig:
    """The learner's current view of the rig, and how it applies to the header's."""

    sensors: Mapping[str, LearnedSensor]
    convention_mix: float = 0.0
    convention_sigma: float = math.inf
    frames: int = 0
    steps: int = 0
    findings: tuple[str, ...] = ()
    """Discrete findings in words (orientation, roll, distance convention)."""
    sigma_bias: float = 0.0
    """Weak returns read long by this many of their reported sigmas."""
    sigma_bias_sigma: float = math.inf
    state: str = "waiting"
    """``waiting`` (no frame with the target seen by both sensors yet), ``learning``,
    ``settled`` (the last steps changed nothing), ``checking`` (a calibration fixed the
    continuous values; only the orientation checks run)."""

    def apply(self, rig: Rig) -> tuple[Rig, RigAdjustment]:
        """The rig with learned poses (yaw, roll) and the corrections beyond a pose."""
        poses = []
        adjust = {}
        for pose in rig.sensors:
            s = self.sensors.get(pose.id, LearnedSensor())
            poses.append(replace(pose, yaw_deg=pose.yaw_deg + s.yaw_offset_deg,
                                 roll_deg=pose.roll_deg + s.roll_deg))
            adjust[pose.id] = SensorAdjustment(s.layout, s.excess_mm, s.pitch_deg,
                                               self.convention_mix, s.noise_factor,
                                               self.sigma_bias)
        return replace(rig, sensors=tuple(poses)), RigAdjustment(adjust)

    def messages(self, rig: Rig) -> list[str]:
        """What was found, in words a user can act on (empty: the header looks right)."""
        out = list(self.findings)
        other = "radial" if rig.distance_model == "axial" else "axial"
        for sid, s in self.sensors.items():
            pose = rig.sensor(sid) if sid in {p.id for p in rig.sensors} else None
            if pose is None:
                continue
            sig_e, sig_yaw, sig_pitch = s.sigma
            if abs(s.yaw_offset_deg) > max(0.5, 3 * sig_yaw):
                out.append(f"sensor {sid} looks {s.yaw_offset_deg:+.1f} deg off its yaw "
                           f"(+-{sig_yaw:.1f}): set yaw_deg = "
                           f"{pose.yaw_deg + s.yaw_offset_deg:.1f}")
            if abs(s.pitch_deg) > max(1.0, 3 * sig_pitch):
                out.append(f"sensor {sid} looks pitched {s.pitch_deg:+.1f} deg "
                           f"(+-{sig_pitch:.1f}): set pitch_deg = "
                           f"{pose.pitch_deg + s.pitch_deg:.1f}")
            if abs(s.excess_mm) > max(5.0, 3 * sig_e):
                out.append(f"sensor {sid} reads the target {s.excess_mm:+.0f} mm beyond its "
                           f"near surface (+-{sig_e:.0f}): effective radius "
                           f"{rig.target_radius_mm - s.excess_mm:.0f} mm instead of "
                           f"{rig.target_radius_mm:.0f}")
            if s.noise_factor > 1.3:
                out.append(f"sensor {sid}'s readings scatter {s.noise_factor:.1f}x more "
                           "than the sigma it reports")
        if abs(self.sigma_bias) > max(0.5, 3 * self.sigma_bias_sigma):
            out.append(f"weak returns read long: {self.sigma_bias:.1f} of their reported "
                       f"sigmas (+-{self.sigma_bias_sigma:.1f}) beyond the surface")
        if abs(self.convention_mix) > max(0.3, 3 * self.convention_sigma) \
                and not any("distance" in f for f in self.findings):
            out.append(f"distance readings lie {self.convention_mix:.0%} of the way from "
                       f"{rig.distance_model} to {other}")
        return out

    def to_dict(self, rig: Rig) -> dict[str, Any]:
        """Plain data for ``/api/health`` and ``evaluate --json``."""
        def num(v: float, nd: int = 2) -> float | None:
            return round(float(v), nd) if math.isfinite(v) else None

        sensors = {}
        for sid, s in self.sensors.items():
            sensors[sid] = {
                "orientation": s.layout.orientation, "roll_deg": num(s.roll_deg, 1),
                "yaw_offset_deg": num(s.yaw_offset_deg), "pitch_deg": num(s.pitch_deg),
                "fov_deg": num(FOV_DEG * s.layout.fov_scale),
                "excess_mm": num(s.excess_mm, 1),
                "effective_radius_mm": num(rig.target_radius_mm - s.excess_mm, 1),
                "noise_factor": num(s.noise_factor),
                "sigma": {k: num(v, 3) for k, v in zip(PER_SENSOR, s.sigma, strict=True)},
            }
        return {"state": self.state, "frames": self.frames, "steps": self.steps,
                "convention_mix": num(self.convention_mix, 3),
                "sigma_bias": num(self.sigma_bias, 2),
                "distance_model": self.distance_model(rig),
                "sensors": sensors, "messages": self.messages(rig)}

    def distance_model(self, rig: Rig) -> str:
        """The convention the readings follow (the rig's until the data say otherwise)."""
        if self.convention_mix > 0.5:
            return "radial" if rig.distance_model == "axial" else "axial"
        return rig.distance_model


class _Ring:
    """The last ``size`` values of a stream (for a running median)."""

    def __init__(self, size: int) -> None:
        self._buf = np.zeros(size)
        self._next = 0
        self.count = 0

    def add(self, values: FloatArray) -> None:
        size = self._buf.shape[0]
        values = values[-size:]
        idx = (self._next + np.arange(values.shape[0])) % size
        self._buf[idx] = values
        self._next = int((self._next + values.shape[0]) % size)
        self.count = min(self.count + values.shape[0], size)

    def median(self) -> float:
        return float(np.median(self._buf[:self.count]))


class _ColumnSample:
    """Both sensors' single-sensor positions for one frame, and their mirror images."""

    __slots__ = ("mirrored", "plain")

    def __init__(self, plain: list[FloatArray], mirrored: list[FloatArray]) -> None:
        self.plain = plain
        self.mirrored = mirrored


@dataclass
class _Silhouette:
    frames: int = 0
    upright: int = 0
    diagonal: list[int] = field(default_factory=lambda: [0, 0])


@dataclass
class RigLearner:
    """Online learning of the rig from the frames the pipeline tracks (see module doc)."""

    rig: Rig
    config: LearnerConfig = field(default_factory=LearnerConfig)
    learn_continuous: bool = True
    """False when a calibration fixed the rig: only the discrete checks run."""
    initial: RigAdjustment | None = None
    """Layouts to start from (a calibration's); default: as the header says (upright)."""

    def __post_init__(self) -> None:
        cfg = self.config
        self._ids = tuple(p.id for p in self.rig.sensors)
        s = len(self._ids)
        self._p = _K * s + 2  # ... then the convention mix and the sigma bias
        self._prior_info = self._prior(cfg.prior_excess_difference_mm, cfg.prior_sigma_bias)
        self._refine_prior = self._prior(cfg.prior_excess_difference_mm,
                                         cfg.refine_sigma_bias_sd)
        self._theta = np.zeros(self._p)
        self._info = self._prior_info.copy()
        self._hb = np.zeros((self._p, self._p))
        self._gb = np.zeros(self._p)
        self._batch = 0
        self._frames = 0
        self._steps = 0
        self._last_t = -math.inf
        start = [(self.initial or RigAdjustment()).of(sid).layout for sid in self._ids]
        self._rows_reversed = [lay.rows_reversed for lay in start]
        self._cols_reversed = [lay.columns_reversed for lay in start]
        self._roll = [0.0] * s
        self._cols_done = [False] * s
        self._col_samples: list[_ColumnSample] = []
        self._col_last_t = -math.inf
        self._bootstrapped = False
        self._boot_frames: list[dict[str, ZoneFrame | None]] = []
        self._boot_last_t = -math.inf
        self._boot_evidence: tuple[float, int] | None = None
        self._boot_job: Iterator[None] | None = None
        self._boot_done = False
        self._grid_result: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
        self._rows_checked = [False] * s
        self._sil = [_Silhouette() for _ in range(s)]
        self._band: list[float | None] = [None] * s
        """Angle (+-45) of a diagonal band the target shows in the chip's own grid."""
        self._band_evidence: list[str | None] = [None] * s
        self._sil_done = [False] * s
        self._sil_last_t = -math.inf
        self._noise = [1.0] * s
        self._noise_samples = [_Ring(512) for _ in range(s)]
        self._origins = np.array([[p.x_mm, p.y_mm] for p in self.rig.sensors])
        self._pitch_rad = np.zeros(s)
        self._min_zones = cfg.min_zones_4x4 if self.rig.resolution == 16 else cfg.min_zones
        self._caps = np.array([*(cfg.max_step[:_K] * s), cfg.max_step[_K], 1.0])
        self._lo = np.array([*(tuple(b[0] for b in cfg.bounds[:_K]) * s), cfg.bounds[_K][0],
                             -1.0])
        self._hi = np.array([*(tuple(b[1] for b in cfg.bounds[:_K]) * s), cfg.bounds[_K][1],
                             8.0])
        self._resolution = np.array([*((0.5, 0.25, 0.2) * s), 0.01, 0.05])
        self._quiet_steps = 0
        self._applied_yaw = [0.0] * s
        self._applied = np.zeros(self._p)
        """Changes smaller than these (mm, deg, deg, mix) do not change the estimator (a
        yaw change rebuilds it: about a millisecond; 0.25 deg moves a target 2-4 mm)."""
        self._rss = np.zeros(2)  # convention ends: mix 0 and mix 1, residual sums
        self._findings: dict[str, str] = {}
        self._position_cov: FloatArray | None = None
        self._theta_cov: FloatArray = np.linalg.inv(self._prior_info).astype(np.float64)
        self._rows_evidence: list[str | None] = [None] * s
        """Why up and down are what they are, in words (None: nothing said it)."""
        self._rows_open = [False] * s
        self._cols_ratio: list[float | None] = [None] * s
        self._cols_assumed = [False] * s
        """Columns reversed on the floor test's word alone, until the column test checks."""
        self._reservoir = FrameReservoir(capacity=cfg.refine_capacity,
                                         per_cell=cfg.refine_per_place)
        self._refine_job: Iterator[None] | None = None
        self._refine_since = 0
        self._refine_quiet = 0
        self._refined = False
        self._new_place = False
        self._refine_active = False
        """The batch refinement has taken over from the online steps."""
        self._refining = cfg.batch_refine and (self.rig.resolution != 16 or cfg.refine_at_4x4)
        self._learned = self._snapshot()

    def _prior(self, excess_difference_mm: float, sigma_bias_sd: float) -> FloatArray:
        """The prior's information matrix around the header's values."""
        cfg = self.config
        s = len(self._ids)
        prior = np.zeros((self._p, self._p))
        for j in range(s):
            prior[_K * j + _YAW, _K * j + _YAW] = cfg.prior_sigma[0] ** 2
            prior[_K * j + _PITCH, _K * j + _PITCH] = cfg.prior_sigma[1] ** 2
            for i in range(s):  # shared plus per-sensor part of the excess
                prior[_K * j, _K * i] = cfg.prior_excess_mm**2 + (
                    excess_difference_mm**2 / 2.0 if i == j else 0.0)
        prior[-2, -2] = cfg.prior_sigma[2] ** 2
        prior[-1, -1] = sigma_bias_sd**2
        return np.linalg.inv(prior).astype(np.float64)

    # --- the pipeline's interface ------------------------------------------------------
    @property
    def learned(self) -> LearnedRig:
        """What has been learned so far."""
        return self._learned

    def observe(self, estimator: BestEstimator, frames: Mapping[str, ZoneFrame | None],
                background: BackgroundModel, t_s: float) -> bool:
        """Learn from the estimator's last fit of ``frames`` (call right after it).

        Returns True when the learned rig changed: the caller then rebuilds its estimator
        from :meth:`LearnedRig.apply`.
        """
        changed = self._check_rows(background)
        if self._boot_job is not None:  # the bootstrap's grid, a few fits per frame
            self._boot_done = False
            for _ in range(self.config.bootstrap_fits_per_frame):
                if next(self._boot_job, "end") == "end":
                    self._boot_job = None
                    break
            estimator.last_fit = None
            return self._boot_done or changed
        if self._refine_job is not None:
            self._refined = False
            for _ in range(self.config.refine_fits_per_frame):
                if next(self._refine_job, "end") == "end":
                    self._refine_job = None
                    break
            if self._refined:
                self._learned = self._snapshot()
                changed = True
        ev = estimator.last_fit
        if not all(self._sil_done) and t_s - self._sil_last_t >= self.config.silhouette_interval_s:
            # The roll is read from the foreground alone: with the roll wrong the fit
            # may keep one sensor only, or none, and must not hold up the finding.
            self._sil_last_t = t_s
            changed |= self._silhouette(frames, background)
        # Once the steps stop moving anything, look at frames less often (down to one in
        # 8 * min_interval_s): the rig does not change, the learner's cost should fade.
        interval = self.config.min_interval_s * 2.0 ** min(self._quiet_steps, 3)
        if ev is None and self._columns_open(t_s) and self._both_see_something(
                frames, background):
            # No joint fit: a sensor whose grid runs the other way makes the two disagree
            # everywhere off its axis. Its own fit still shows where it sees the target.
            self._col_last_t = t_s
            changed |= self._singles(estimator, frames, background, True)
            if changed:
                self._learned = self._snapshot()
            return changed
        if ev is None or t_s - self._last_t < interval:
            if changed:  # (a roll found: the estimator must look through it at once)
                self._learned = self._snapshot()
            return changed
        z = self.rig.resolution
        seen = (ev.code == USED) | (ev.code == OUTLIER)
        if len(self._ids) < 2 or min(int(np.count_nonzero(seen[j * z:(j + 1) * z]))
                                     for j in range(len(self._ids))) < self._min_zones:
            return changed
        self._last_t = t_s
        self._frames += 1
        if self.learn_continuous and self._refining:
            # Raw frames do not depend on what is believed about the rig: kept from the
            # first, the spots seen while the discrete questions were open count too.
            self._new_place |= self._reservoir.add(frames, ev.x_mm, ev.y_mm)
            self._refine_since += 1
        if self._columns_open(t_s) and self._off_axis(estimator, ev):
            self._col_last_t = t_s
            changed |= self._singles(estimator, frames, background, True)
        if self.learn_continuous and not self._bootstrapped and not changed \
                and t_s - self._boot_last_t >= self.config.bootstrap_interval_s:
            self._boot_last_t = t_s
            self._boot_frames.append(dict(frames))
            if len(self._boot_frames) >= self.config.bootstrap_frames:
                self._boot_job = self._bootstrap(estimator, background)
        if self.learn_continuous and self._bootstrapped and not changed \
                and min(self._zone_counts(estimator, ev)) >= self._min_zones:
            changed |= self._bundle(estimator, ev)
            if self._refining:
                self._schedule_refinement(estimator, background)
        if changed:
            self._learned = self._snapshot()
        return changed

    # --- discrete: the four ways a grid can run, in the world ---------------------------
    def _roll_for(self, j: int, rows: bool, cols: bool) -> float:
        """The roll (deg, beyond the header's) sensor ``j`` gets with this layout: a band's
        gives it (:meth:`_snapshot`), else none."""
        band = self._band[j]
        if band is None:
            return 0.0
        # A roll r shows a vertical target at -r in an upright grid; a mirror-like
        # layout (one axis reversed) turns the chip's angle round, a 180 deg one
        # (both) keeps it; relative to the roll the rig already has.
        offset = -(band if rows == cols else -band) - self.rig.sensors[j].roll_deg
        return (offset + 90.0) % 180.0 - 90.0

    def _left_up(self, j: int, rows: bool, cols: bool) -> tuple[FloatArray, FloatArray]:
        """How far each chip zone's centre ray of sensor ``j`` points left and up with this
        layout and its roll (header's and learned), shape (Z,) each."""
        az, el, _half = ZoneLayout(rows, cols).angles_deg(self.rig.resolution)
        rays = local_axial_rays(az, el)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        roll = self.rig.sensors[j].roll_deg + self._roll_for(j, rows, cols)
        turned = rays @ rotation_matrix(0.0, 0.0, roll).T
        return turned[:, 1], turned[:, 2]

    def _turned(self, j: int, *, left: bool, up: bool) -> tuple[bool, bool]:
        """The layout (rows, columns reversed) of sensor ``j`` that turns its zones' left
        and/or up round and keeps the rest, with the roll each layout gets. Reversed rows
        are not always "up turned round": with a roll of 135 deg in the header and a band
        they turn left and right round instead."""
        l0, u0 = self._left_up(j, self._rows_reversed[j], self._cols_reversed[j])
        for rows in (False, True):
            for cols in (False, True):
                lk, uk = self._left_up(j, rows, cols)
                if (float(lk @ l0) < 0.0) == left and (float(uk @ u0) < 0.0) == up:
                    return rows, cols
        raise AssertionError("unreachable: the four layouts cover every turn")

    def _turn(self, j: int, *, left: bool, up: bool) -> None:
        self._rows_reversed[j], self._cols_reversed[j] = self._turned(j, left=left, up=up)

    # --- discrete: rows from the floor -------------------------------------------------
    def _check_rows(self, background: BackgroundModel) -> bool:
        """Which way is up, from the learned empty scene: the floor and the frame's boards
        are near surfaces below the sensors, so in an upright sensor near returns show in
        its bottom rows and not in its top ones (far walls and a ceiling may show there).
        Sets the rows of a sensor whose top rows see them; records the evidence either
        way (the column test uses it to tell upside down from mirrored)."""
        changed = False
        for j, sid in enumerate(self._ids):
            if self._rows_checked[j] or not background.is_learned(sid):
                continue
            dist = background.distances(sid)
            if dist is None or dist.shape[0] != self.rig.resolution:
                continue
            self._rows_checked[j] = True
            n = grid_size(self.rig.resolution)
            q = max(1, round(n * self.config.floor_quarter))
            near = np.isfinite(dist) & (dist < self.config.near_factor
                                        * max(self.rig.baseline_mm, 500.0))
            # The rows that look highest and lowest as the layout and the header's roll
            # have it (upright: the top rows; with roll_deg = 180: the bottom ones).
            _left, up = self._left_up(j, self._rows_reversed[j], self._cols_reversed[j])
            rows_up = up.reshape(n, n).mean(axis=1)
            near_rows = near.reshape(n, n)
            if rows_up[0] < rows_up[-1]:
                near_rows = near_rows[::-1]
            top, bottom = int(near_rows[:q].sum()), int(near_rows[-q:].sum())
            need = max(2, n // 2)
            zones = q * n
            ratio = self.config.ratio * 0.75
            where = (f"{top} of the {zones} zones of its top rows and {bottom} of the {zones} "
                     "of its bottom rows return a near surface (floor, boards)")
            if top >= need and (top + 1) >= ratio * (bottom + 1):
                self._rows_evidence[j] = f"its top rows see the floor: {where}"
                # Up turned round alone is a mirror image turned over; the common case is a
                # sensor upside down (up and left). Take that until the column test says
                # otherwise (with the rows' grid wrong, the joint fit drops the sensor and
                # the column test would never see a frame).
                assume = not self._cols_done[j]
                self._turn(j, left=assume, up=True)
                self._cols_assumed[j] = assume
                self._reset_sensor(j)
                changed = True
            elif bottom >= need and (bottom + 1) >= ratio * (top + 1):
                self._rows_evidence[j] = f"its bottom rows see the floor: {where}"
        if changed:
            self._learned = self._snapshot()
        return changed

    # --- discrete: roll from the target's silhouette -------------------------------------
    def _silhouette(self, frames: Mapping[str, ZoneFrame | None],
                    background: BackgroundModel) -> bool:
        """Roll by 45 deg: a vertical target shows as a vertical band of zones in an
        upright sensor and as a diagonal one in a sensor rolled by 45 deg. Per frame the
        nearest connected group of foreground zones (within ``silhouette_depth_mm`` of its
        nearest zone) is classified by the principal axis of its zones; a roll is taken
        when most of ``silhouette_min_frames`` classified frames agree on it."""
        z = self.rig.resolution
        n = grid_size(z)
        cfg = self.config
        changed = False
        for j, sid in enumerate(self._ids):
            if self._sil_done[j]:
                continue
            frame = frames.get(sid)
            fg = _foreground(frame, sid, background, z)
            if frame is None or fg is None:
                continue
            group = _nearest_group(frame.distance_mm, fg, n, cfg.silhouette_depth_mm)
            if group.size < cfg.silhouette_min_zones:
                continue
            # In the chip's own grid: the layout may still change, the roll follows it.
            r, c = (group // n).astype(float), (group % n).astype(float)
            r -= r.mean()
            c -= c.mean()
            srr, scc, src = float(r @ r), float(c @ c), float(r @ c)
            # Angle of the group's long axis from the grid's vertical (rows run down,
            # column indices grow toward the sensor's right as seen from behind).
            angle = 0.5 * math.degrees(math.atan2(2.0 * src, srr - scc))
            tr, det = srr + scc, srr * scc - src * src
            disc = math.sqrt(max(tr * tr / 4.0 - det, 0.0))
            if tr / 2.0 + disc < 2.0 * max(tr / 2.0 - disc, 1e-9):
                continue  # not elongated: says nothing
            sil = self._sil[j]
            sil.frames += 1
            if abs(angle) < 20.0:
                sil.upright += 1
            elif abs(abs(angle) - 45.0) < 15.0:
                sil.diagonal[0 if angle > 0 else 1] += 1
            if sil.frames < cfg.silhouette_min_frames:
                continue
            self._sil_done[j] = True
            best = int(np.argmax(sil.diagonal))
            if sil.diagonal[best] < 0.75 * sil.frames:
                continue
            band = 45.0 if best == 0 else -45.0
            self._band[j] = band
            self._band_evidence[j] = (
                f"the target shows as a band {band:+.0f} deg from vertical in its zones in "
                f"{sil.diagonal[best]} of {sil.frames} frames, upright in {sil.upright}")
            # A column decision taken under the wrong roll compared single fits through
            # the wrong zone directions: the test runs again.
            self._cols_done[j] = False
            self._cols_ratio[j] = None
            self._floor_along_band(j, band, background)
            self._reset_sensor(j)
            # The bootstrap's excess and convention were fitted with the wrong zone
            # shapes: it runs again, as after a column decision.
            self._bootstrapped = False
            self._boot_frames.clear()
            changed = True
        return changed

    def _floor_along_band(self, j: int, band: float, background: BackgroundModel) -> None:
        """Which end of a rolled sensor's band is down: the floor lies at one end of the
        vertical the band shows, the corner its rows' test sees only in part. A band at
        +-45 deg fits a roll r and r + 180 alike; the near returns of the empty scene at
        either end of its axis tell them apart, as the rows do for an upright sensor."""
        sid = self._ids[j]
        dist = background.distances(sid)
        if dist is None or dist.shape[0] != self.rig.resolution or self.rig.resolution == 16 \
                or not self.learn_continuous:
            # (at 4x4 an end of the band is a zone or two: too few to tell; a calibration
            # searched the layouts at known spots, its choice stands)
            return
        n = grid_size(self.rig.resolution)
        r, c = np.divmod(np.arange(n * n), n)
        a = math.radians(band)
        # Along the band's axis from its grid-top end (rows run down) to its bottom end.
        t = (r - (n - 1) / 2.0) * math.cos(a) + (c - (n - 1) / 2.0) * math.sin(a)
        span = float(np.max(np.abs(t)))
        end = span * (1.0 - 2.0 * self.config.floor_quarter)
        near = np.isfinite(dist) & (dist < self.config.near_factor
                                    * max(self.rig.baseline_mm, 500.0))
        top_end, bottom_end = t < -end, t > end
        top, bottom = int(np.count_nonzero(near & top_end)), \
            int(np.count_nonzero(near & bottom_end))
        need = max(2, n // 4)
        ratio = self.config.ratio * 0.75
        where = (f"along its band, {top} zones at the top end and {bottom} at the bottom end "
                 "return a near surface (floor, boards)")
        if top >= need and (top + 1) >= ratio * (bottom + 1):
            floor_at_top = True
        elif bottom >= need and (bottom + 1) >= ratio * (top + 1):
            floor_at_top = False
        else:
            return
        # Which end looks up as the layout and the rolls now have it: the floor must lie at
        # the other.
        _left, up = self._left_up(j, self._rows_reversed[j], self._cols_reversed[j])
        top_looks_up = float(up[top_end].mean()) > float(up[bottom_end].mean())
        wrong = floor_at_top == top_looks_up
        # Up turned round (alone, or with left until the column test decides: turned, the
        # common case, not mirrored), left kept; for a rolled sensor as for an upright one,
        # the floor sets up and down, the column test left and right, and together they
        # tell a mirrored sensor from a turned one.
        if wrong:
            self._turn(j, left=False, up=True)
        mirror_like = self._rows_reversed[j] != self._cols_reversed[j]
        if not self._cols_done[j] and mirror_like != self.rig.sensors[j].mirrored:
            # (a column decision before the roll was known was dropped: turned stands)
            self._turn(j, left=True, up=False)
            self._cols_assumed[j] = True
        elif wrong and not self._cols_done[j]:
            self._cols_assumed[j] = True
        self._rows_evidence[j] = (f"its {'top' if floor_at_top else 'bottom'} end sees the "
                                  f"floor: {where}")

    # --- discrete: columns from the two sensors' agreement -------------------------------
    def _columns_open(self, t_s: float) -> bool:
        """Whether the column test wants another frame now."""
        return not all(self._cols_done) \
            and len(self._col_samples) < self.config.mirror_max_samples \
            and t_s - self._col_last_t >= self.config.mirror_interval_s

    def _both_see_something(self, frames: Mapping[str, ZoneFrame | None],
                            background: BackgroundModel) -> bool:
        """Whether every sensor has enough zones nearer than its learned empty scene."""
        z = self.rig.resolution
        for sid in self._ids:
            fg = _foreground(frames.get(sid), sid, background, z)
            if fg is None or int(np.count_nonzero(fg)) < self._min_zones:
                return False
        return True

    def _off_axis(self, estimator: BestEstimator, ev: FitEvidence) -> bool:
        """Whether the joint fit puts the target where an undecided sensor's mirror image
        would lie clearly elsewhere (the test costs two single-sensor fits)."""
        for j, pose in enumerate(estimator.rig.sensors):
            if self._cols_done[j]:
                continue
            v = np.array([ev.x_mm - pose.x_mm, ev.y_mm - pose.y_mm])
            u = np.array([math.cos(pose.yaw_deg * _DEG), math.sin(pose.yaw_deg * _DEG)])
            across = abs(float(v[0] * u[1] - v[1] * u[0]))  # distance from the axis
            if 2.0 * across > self.config.mirror_min_separation_mm:
                return True
        return False

    def _singles(self, estimator: BestEstimator, frames: Mapping[str, ZoneFrame | None],
                 background: BackgroundModel, columns: bool) -> bool:
        """Each sensor's own fit of this frame: for the column test and for the first
        guess of the range excess (:meth:`_bootstrap_excess`)."""
        plain, mirrored = [], []
        for sid in self._ids:
            only = {s: (f if s == sid else None) for s, f in frames.items()}
            raw = estimator.estimate_raw(only, background)
            if not raw.valid or raw.x_mm is None or raw.y_mm is None:
                estimator.last_fit = None
                return False
            pose = estimator.rig.sensor(sid)
            o = pose.position_mm[:2]
            u = np.array([math.cos(pose.yaw_deg * _DEG), math.sin(pose.yaw_deg * _DEG)])
            p = np.array([raw.x_mm, raw.y_mm])
            v = p - o
            plain.append(p)
            mirrored.append(o + 2.0 * (v @ u) * u - v)
        estimator.last_fit = None
        sample = _ColumnSample(plain, mirrored)
        changed = False
        if columns:
            self._col_samples.append(sample)
            changed = self._decide_columns()
        return changed

    def _bootstrap(self, estimator: BestEstimator, background: BackgroundModel
                   ) -> Iterator[None]:
        """A first, robust guess of the range excess both sensors share and of the
        distance convention, from a few stored frames.

        The Gauss-Newton steps need a joint fit that keeps zones of both sensors, but a
        target read 60 mm beyond its surface makes the two sensors disagree by that much
        and the joint fit keeps one sensor and rejects the other; radial readings on an
        axial rig do the same at the edges of the field of view. So the frames are fitted
        on a grid of excesses (and both ends of the convention), and the grid point whose
        fits explain the target zones best (mean biweight loss per zone: a rejected zone
        costs its cap) starts the fit, refined by a parabola through its neighbours.

        A sensor whose columns were just found reversed, with no word from the floor on
        its rows, is tried both ways (upside down, mirrored): the rows decide which zones
        look below the horizon, where the floor joins the target's pulse.
        """
        base = estimator.adjustment
        variants: list[tuple[int | None, RigAdjustment]] = [(None, base)]
        for j in (j for j, open_ in enumerate(self._rows_open) if open_):
            sid = self._ids[j]
            lay = base.of(sid).layout
            rows, cols = self._turned(j, left=False, up=True)
            if self._roll_for(j, rows, cols) != self._roll_for(j, lay.rows_reversed,
                                                                lay.columns_reversed):
                continue  # (that layout needs another roll: the estimator's rig has one)
            turned = replace(lay, rows_reversed=rows, columns_reversed=cols)
            variants.append((j, RigAdjustment({**dict(base.sensors),
                                               sid: replace(base.of(sid), layout=turned)})))
        results = []
        for _j, adjust in variants:  # one grid point per frame: no burst of fits
            yield from self._grid(estimator, adjust, background)
            results.append(self._grid_result)
        self._boot_frames.clear()
        self._bootstrapped = True
        self._rows_open = [False] * len(self._ids)
        pick = 0
        for k in range(1, len(results)):
            if results[k][0] * 1.2 < results[pick][0]:
                pick = k
        cost, excess, mix, ratio = results[pick]
        changed_rows = variants[pick][0]
        if changed_rows is not None:
            picked = variants[pick][1].of(self._ids[changed_rows]).layout
            self._rows_reversed[changed_rows] = picked.rows_reversed
            self._cols_reversed[changed_rows] = picked.columns_reversed
            self._col_samples.clear()
            self._rows_evidence[changed_rows] = (
                f"its rows fit the target {results[0][0] / cost:.1f}x better this way")
        self._boot_evidence = (ratio, int(mix))
        for j in range(len(self._ids)):
            self._theta[_K * j + _EXCESS] = excess
        self._theta[_MIX] = float(mix)
        # The grid's answer is where the steps start, not a measurement: it can be off by
        # most of a grid step, and the steps must be free to move it.
        self._info = self._prior_info.copy()
        self._hb[:] = 0.0
        self._gb[:] = 0.0
        self._batch = 0
        self._rss[:] = 0.0
        self._learned = self._snapshot()
        self._boot_done = True

    def _grid(self, estimator: BestEstimator, base: RigAdjustment, background: BackgroundModel
              ) -> Iterator[None]:
        """The bootstrap's search for one set of layouts: the best mean loss per zone, its
        excess, its convention end and how much worse the other end's best is. A coarse
        grid (``bootstrap_excess_mm``), then the two points halfway to the best one's
        neighbours, then a parabola through the best and its two nearest."""
        cfg = self.config
        lo, hi, step = cfg.bootstrap_excess_mm
        coarse = np.arange(lo, hi + 1e-9, step)
        if any(base.of(sid).layout != estimator.adjustment.of(sid).layout for sid in self._ids):
            estimator = BestEstimator(estimator.rig, estimator.config, base)
        cap = estimator.config.tukey_c
        z = self.rig.resolution
        foreground = []
        for frames in self._boot_frames:
            masks = [_foreground(frames.get(sid), sid, background, z) for sid in self._ids]
            foreground.append(sum(int(np.count_nonzero(m)) for m in masks if m is not None))
        results: list[tuple[float, float, float, float]] = []  # (cost, excess, mix, kept)
        for mix in (0.0, 1.0):
            tried: dict[float, float] = {}
            kept: dict[float, float] = {}

            def cost(excess: float, mix: float = mix, tried: dict[float, float] = tried,
                     kept: dict[float, float] = kept) -> float:
                adjust = RigAdjustment({sid: replace(base.of(sid), excess_mm=float(excess),
                                                     convention_mix=mix)
                                        for sid in self._ids})
                trial = estimator.with_readings(adjust)
                total, zones, fitted, fit_zones = 0.0, 0, 0.0, 0
                for frames, seen in zip(self._boot_frames, foreground, strict=True):
                    raw = trial.estimate_raw(frames, background)
                    ev = trial.last_fit
                    if not raw.valid or ev is None:
                        total += max(seen, 20)
                        zones += max(seen, 20)
                        fitted += 20.0
                        fit_zones += 20
                        continue
                    r = np.minimum(np.abs(ev.residual[:ev.n]), cap) / cap
                    loss = float(np.sum(1.0 - (1.0 - r * r) ** 3))
                    # The excess is chosen with every zone that sees something counted,
                    # explained or not: a fit that keeps few zones (a target put far
                    # away) must not look better for it ...
                    total += loss + max(seen - ev.n, 0)
                    zones += max(seen, ev.n)
                    # ... layouts are compared on the zones their fits keep (which way
                    # the rows run shows in how the target's own zones fit).
                    fitted += loss
                    fit_zones += ev.n
                kept[excess] = fitted / max(fit_zones, 1)
                # (at 4x4 a zone or two per row sees the target: the zones a fit leaves
                # out say little: counting them put randomised rig 1 at 116 mm, not 38)
                tried[excess] = total / max(zones, 1) if z != 16 else kept[excess]
                return tried[excess]

            for e in ([0.0] if self.rig.resolution == 16 else []) + coarse.tolist():
                cost(e)
                yield
            best = min(tried, key=tried.__getitem__)
            for e in (best - step / 2.0, best + step / 2.0):
                if lo <= e <= hi:
                    cost(e)
                    yield
            xs = sorted(tried)
            best = min(tried, key=tried.__getitem__)
            k = xs.index(best)
            excess = best
            if 0 < k < len(xs) - 1:  # parabola through the best and its neighbours
                (x0, x1, x2) = xs[k - 1:k + 2]
                c0, c1, c2 = tried[x0], tried[x1], tried[x2]
                denom = (x0 - x1) * (x0 - x2) * (x1 - x2)
                a = (x2 * (c1 - c0) + x1 * (c0 - c2) + x0 * (c2 - c1)) / denom
                b = (x2 * x2 * (c0 - c1) + x1 * x1 * (c2 - c0) + x0 * x0 * (c1 - c2)) / denom
                if a > 0:
                    excess = min(max(-b / (2 * a), x0), x2)
            # At 4x4 the header's value stands unless the grid's best fits clearly better:
            # with a zone or two per row the loss is flat and a large excess can win by
            # chance (a nominal rig's best grid point lay 34 mm off); at 8x8 the grid's best
            # is taken as it is.
            if self.rig.resolution == 16 and tried[best] * 1.3 > tried[0.0]:
                excess, best = 0.0, 0.0
            results.append((tried[best], excess, mix, kept[best]))
        # The other convention must fit clearly better: at 4x4 its row profile trades
        # against the excess.
        own, other_end = results
        chosen, other = (other_end, own) if other_end[0] * 1.25 < own[0] else (own, other_end)
        self._grid_result = (chosen[3], chosen[1], chosen[2], other[0] / max(chosen[0], 1e-9))

    def _combo_costs(self) -> FloatArray | None:
        """Disagreement cost of each (sensor 0 mirrored?, sensor 1 mirrored?) over the
        column samples, (2, 2).

        A range excess pushes each sensor's own fit back along its line of sight, by the
        same ``e`` for both: ``q_j + e u_j``. So only the part of the disagreement
        ``q_0 - q_1`` across ``u_0 - u_1`` counts (whatever the excess); a mirror image
        moves a sensor's point across its line of sight, which that part sees."""
        if len(self._ids) != 2 or not self._col_samples:
            return None
        cap2 = 200.0**2
        floor2 = 20.0**2
        plain = np.array([smp.plain for smp in self._col_samples])  # (S, sensor, xy)
        mirr = np.array([smp.mirrored for smp in self._col_samples])
        costs = np.zeros((2, 2))
        for a in range(2):
            for b in range(2):
                qa = (mirr if a else plain)[:, 0]
                qb = (mirr if b else plain)[:, 1]
                ua = qa - self._origins[0]
                ub = qb - self._origins[1]
                du = ua / np.hypot(*ua.T)[:, None] - ub / np.hypot(*ub.T)[:, None]
                d = qa - qb
                along = np.sum(d * du, axis=1) / np.maximum(np.sum(du * du, axis=1), 1e-9)
                across = d - along[:, None] * du
                d2 = np.sum(across * across, axis=1)
                costs[a, b] = float(np.sum(np.minimum(d2, cap2) + floor2))
        return costs

    def _decide_columns(self) -> bool:
        cfg = self.config
        s = len(self._ids)
        if s != 2:
            return False
        costs = self._combo_costs()
        if costs is None:
            return False
        plain = np.array([smp.plain for smp in self._col_samples])
        mirr = np.array([smp.mirrored for smp in self._col_samples])
        apart = np.hypot(*(plain - mirr).transpose(2, 0, 1))  # (S, 2)
        reach = np.hypot(*(plain - self._origins[None]).transpose(2, 0, 1))
        # A yaw error of a few degrees moves a point across its line of sight too: a
        # mirror image tells only when it lies farther away than such errors reach.
        need = np.maximum(cfg.mirror_min_separation_mm, cfg.mirror_min_angle * reach)
        informative = np.count_nonzero(apart > need, axis=0).tolist()
        changed = False
        for j in range(s):
            if self._cols_done[j] or informative[j] < cfg.mirror_min_frames:
                continue
            as_is = costs[0].min() if j == 0 else costs[:, 0].min()
            flip = costs[1].min() if j == 0 else costs[:, 1].min()
            if flip * cfg.flip_ratio <= as_is:
                self._cols_done[j] = True
                self._cols_ratio[j] = as_is / flip
                # Left and right turn round. For a vertical target a sensor upside down
                # (roll 180) and one whose image is mirrored look the same; unless the
                # floor says which way is up, take the common mistake: upside down (up
                # turned round too). With word from the floor, up stays as it set it.
                unknown_up = self._rows_evidence[j] is None
                self._turn(j, left=True, up=unknown_up)
                if unknown_up:
                    self._rows_open[j] = True  # the bootstrap tries up both ways
                self._reset_sensor(j)
                self._col_samples.clear()
                self._bootstrapped = False
                self._boot_frames.clear()
                changed = True
            elif as_is * cfg.ratio <= flip or informative[j] >= cfg.mirror_max_frames:
                self._cols_done[j] = True
                if as_is * cfg.ratio <= flip and self._cols_assumed[j]:
                    # The columns the floor test assumed are confirmed: that is evidence.
                    self._cols_ratio[j] = flip / as_is
                    changed = True
                self._cols_assumed[j] = False
        return changed

    # --- continuous: Gauss-Newton with the positions eliminated --------------------------
    def _bundle(self, estimator: BestEstimator, ev: FitEvidence) -> bool:
        """Add one frame's information about the continuous parameters (position
        eliminated); every ``batch_frames`` frames take a step."""
        n = ev.n
        s = len(self._ids)
        jt = self.parameter_jacobian(estimator, ev)
        gram, a_inv_b, h, g = self._reduced(ev, jt)
        # How the fitted position moves with the parameters: dp = -A^-1 B dtheta, so the
        # parameters' uncertainty puts this covariance on the position (honest sigma).
        self._position_cov = a_inv_b @ self._theta_cov @ a_inv_b.T
        fw = self.config.frame_weight
        self._hb += h * fw
        self._gb += g * fw
        if self._batch % 2 == 0:  # every other frame: the words need no more
            self._convention_evidence(gram, s)
        if self._batch % 2 == 1:  # the noise scale: every other frame is plenty
            kept = ev.weight[:n] > 0.0
            ts = ev.zones[:n] // self.rig.resolution
            scaled = np.abs(ev.residual[:n])
            for j in range(s):
                sel = kept & (ts == j)
                if sel.any():
                    self._noise_samples[j].add(scaled[sel] * self._noise[j])
        self._batch += 1
        if self._batch < self.config.batch_frames:
            return False
        return self._step()

    def _reduced(self, ev: FitEvidence, jt: FloatArray
                 ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """One frame's Gram matrix of ``[J_position, J_parameters, r]`` (weighted), and
        with the position eliminated (Schur complement): ``A^-1 B``, the parameters'
        normal matrix and gradient."""
        p = self._p
        basis = np.column_stack([ev.jacobian.T, jt, ev.residual])
        gram = (basis * ev.weight[:, None]).T @ basis
        (a00, a01), (_a10, a11) = gram[:2, :2].tolist()
        a00 += 1e-9
        a11 += 1e-9
        det = a00 * a11 - a01 * a01
        a_inv = np.array([[a11, -a01], [-a01, a00]]) / det  # 2 x 2 by hand
        b = gram[:2, 2:2 + p]
        a_inv_b = a_inv @ b
        h = gram[2:2 + p, 2:2 + p] - b.T @ a_inv_b
        g = gram[2:2 + p, -1] - a_inv_b.T @ gram[:2, -1]
        return gram, a_inv_b, h, g

    # --- continuous: batch refinement over stored frames ---------------------------------
    def _schedule_refinement(self, estimator: BestEstimator, background: BackgroundModel
                             ) -> None:
        """Start a refinement when the stored frames hold enough that is new: a place
        not seen before, or ``refine_every`` frames (fewer as the refinements go quiet)."""
        cfg = self.config
        due = cfg.refine_every * 2 ** min(self._refine_quiet, 3)
        # (the spread, pairwise over the stored cells, last: only when one is due)
        if self._refine_job is None and (self._new_place or self._refine_since >= due) \
                and len(self._reservoir) >= cfg.refine_min_frames \
                and self._reservoir.spread_mm >= cfg.refine_min_spread_mm:
            self._refine_since = 0
            self._new_place = False
            self._refine_job = self._refine(estimator, background)

    def _estimator_for(self, theta: FloatArray, estimator: BestEstimator) -> BestEstimator:
        """An estimator with the continuous parameters ``theta`` (exactly: no yaw
        resolution) and the current layouts, rolls and noise."""
        sensors = {}
        for j, sid in enumerate(self._ids):
            th = theta[_K * j:_K * j + _K]
            sensors[sid] = LearnedSensor(
                layout=ZoneLayout(self._rows_reversed[j], self._cols_reversed[j]),
                roll_deg=self._roll[j], excess_mm=float(th[_EXCESS]),
                yaw_offset_deg=float(th[_YAW]), pitch_deg=float(th[_PITCH]),
                noise_factor=self._noise[j])
        learned = LearnedRig(sensors, float(theta[_MIX]), sigma_bias=float(theta[_BIAS]))
        rig, adjustment = learned.apply(self.rig)
        return BestEstimator(rig, estimator.config, adjustment)

    def _refine(self, estimator: BestEstimator, background: BackgroundModel
                ) -> Iterator[None]:
        """Batch Gauss-Newton over the stored frames, with backtracking: each evaluation
        refits every frame at the parameters tried (the positions re-fitted, then
        eliminated) and scores them by the fits' robust loss plus the prior. A step that
        does not lower that score is halved and tried again: near the valley where a
        sensor's excess trades against its yaw the linearisation can point uphill.
        Unlike the online steps, every frame is linearised where the parameters now stand
        and no spot is forgotten, so spots in different directions separate the two."""
        cfg = self.config
        stored = list(self._reservoir)
        # The empty scene as it is now: the online model keeps learning while the job
        # runs, and scores of parameter sets must compare the same fits.
        background = copy.deepcopy(background)
        w = cfg.refine_frame_weight
        cap = estimator.config.tukey_c
        # (the words about the distance convention still come from the online steps)
        held = [] if cfg.refine_mix else [self._p + _MIX]
        if not cfg.refine_pitch:
            held += [_K * j + _PITCH for j in range(len(self._ids))]
        free = np.delete(np.arange(self._p), held)
        fixed = np.setdiff1d(np.arange(self._p), free)
        theta = self._theta.copy()
        # The prior: the header's values, but the sigma bias around the online steps'.
        centre = np.zeros(self._p)
        centre[_BIAS] = theta[_BIAS]
        prior = self._refine_prior
        best: tuple[float, FloatArray, FloatArray] | None = None
        step = np.zeros(self._p)
        for _ in range(cfg.refine_evaluations):
            est = self._estimator_for(theta, estimator)
            h = np.zeros((self._p, self._p))
            g = np.zeros(self._p)
            loss = 0.0
            used = 0
            for frames in stored:
                raw = est.estimate_raw(frames, background)
                ev = est.last_fit
                if raw.valid and ev is not None \
                        and min(self._zone_counts(est, ev)) >= self._min_zones:
                    _gram, _aib, hk, gk = self._reduced(ev, self.parameter_jacobian(
                        est, ev, theta))
                    h += hk
                    g += gk
                    r = np.minimum(np.abs(ev.residual) / cap, 1.0)
                    loss += float(np.sum(1.0 - (1.0 - r * r) ** 3)) * cap * cap / 6.0
                    used += 1
                else:  # a frame the parameters lose costs as much as a poor fit
                    loss += 10.0 * cap * cap / 6.0
                yield
            if used < cfg.refine_min_frames:
                return
            score = w * loss + 0.5 * float((theta - centre) @ prior @ (theta - centre))
            if best is not None and score >= best[0]:
                step *= 0.5  # uphill: back to the best, half as far
                theta = np.clip(best[1] + step, self._lo, self._hi)
                continue
            best = (score, theta.copy(), h)
            a = (prior + w * h)[np.ix_(free, free)]
            rhs = (w * (h @ theta - g) + prior @ centre - (prior + w * h)[:, fixed]
                   @ theta[fixed])[free]
            try:
                solved = np.linalg.solve(a, rhs)
            except np.linalg.LinAlgError:
                break
            target = theta.copy()
            target[free] = solved
            step = np.clip(target - theta, -self._caps, self._caps)
            theta = np.clip(theta + step, self._lo, self._hi)
        if best is None:
            return
        _score, theta, h = best
        # The held values moved with the online steps while this ran: theirs stand.
        theta[fixed] = self._theta[fixed]
        moved = bool((np.abs(theta - self._theta) > self._resolution)[free].any())
        self._refine_quiet = 0 if moved else self._refine_quiet + 1
        self._quiet_steps = self._refine_quiet
        self._theta = theta
        self._info = self._prior_info + cfg.frame_weight * h
        self._hb[:] = 0.0
        self._gb[:] = 0.0
        self._batch = 0
        self._refined = True
        self._refine_active = True

    def parameter_jacobian(self, estimator: BestEstimator, ev: FitEvidence,
                           theta: FloatArray | None = None) -> FloatArray:
        """Derivatives of the fit's normalised residuals by the continuous parameters at
        the fitted position, shape (M, P): a yaw turns the target about the sensor, so
        ``d r / d yaw = -J . t`` with ``t`` the tangential vector (per radian); the excess
        shifts every target reading, pitch and convention mix scale them. ``theta``: the
        parameters the estimator was built with (default: the applied ones)."""
        z = self.rig.resolution
        rows = ev.zones
        n = ev.n
        m = rows.shape[0]
        p = self._p
        sens = rows // z
        origin = self._origins[sens]
        tang = np.column_stack([origin[:, 1] - ev.y_mm, ev.x_mm - origin[:, 0]])
        jac = ev.jacobian  # (2, M)
        jt = np.zeros((m, p))
        all_rows = np.arange(m)
        jt[all_rows, _K * sens + _YAW] = -(jac[0] * tang[:, 0] + jac[1] * tang[:, 1]) * _DEG
        target = all_rows[:n]
        ts = sens[:n]
        zr = rows[:n]
        inv_sig = 1.0 / ev.sigma_mm
        d = ev.reading_mm
        at = self._applied if theta is None else theta
        pitch_rad = self._pitch_rad if theta is None \
            else np.radians(theta[_PITCH:_K * len(self._ids):_K])
        pitch = pitch_rad[ts]
        tan_el = estimator.zone_tan_elevation[zr]
        s_pitch = np.cos(pitch) - tan_el * np.sin(pitch)
        q1 = estimator.zone_convention[zr] - 1.0
        mix = 1.0 + at[_MIX] * q1
        jt[target, _K * ts + _EXCESS] = -inv_sig
        jt[target, _K * ts + _PITCH] = d * mix * (-np.sin(pitch) - tan_el * np.cos(pitch)) \
            * (_DEG * inv_sig)
        jt[target, p + _MIX] = d * s_pitch * q1 * inv_sig
        jt[target, p + _BIAS] = -ev.reported_sigma_mm * inv_sig
        return jt

    def _convention_evidence(self, gram: FloatArray, s: int) -> None:
        """Residual sums of this frame at convention mix 0 and 1, with the position and
        the range excesses re-fitted (linearly), for the words about the distance model.
        From the frame's Gram matrix: columns 0-1 the position, 2 + K j the excesses,
        2 + P - 1 the mix, the last the residual."""
        p = self._p
        fit = [0, 1, *(2 + _K * j + _EXCESS for j in range(s))]
        mix_col = 2 + p + _MIX
        gxx = gram[np.ix_(fit, fit)] + np.eye(len(fit)) * 1e-9
        now = self._applied[_MIX]
        for end in (0, 1):
            dm = end - now
            # y = r + dm * c; RSS = y'y - y'X (X'X)^-1 X'y
            yy = gram[-1, -1] + 2 * dm * gram[mix_col, -1] + dm * dm * gram[mix_col, mix_col]
            xy = gram[fit, -1] + dm * gram[fit, mix_col]
            self._rss[end] += float(yy - xy @ np.linalg.solve(gxx, xy))

    def _step(self) -> bool:
        """One damped Gauss-Newton step from the batch and the information before it."""
        cfg = self.config
        h = self._info + self._hb
        # The batch was linearised where the estimator stood (the applied values ``a``),
        # the information before it is centred on the estimate: minimise
        # (t - t_old)' I (t - t_old) / 2 + g' (t - a) + (t - a)' H (t - a) / 2.
        a = self._applied
        before = self._applied.copy()
        estimate_before = self._theta.copy()
        try:
            target = np.linalg.solve(h, self._info @ self._theta + self._hb @ a - self._gb)
        except np.linalg.LinAlgError:
            target = self._theta.copy()
        delta = np.clip(target - self._theta, -self._caps, self._caps)
        if self._refine_active:
            owned = np.zeros(self._p, bool)  # the refinements own the per-sensor values
            owned[:_MIX] = True
            owned[_MIX] = cfg.refine_mix
            if not cfg.refine_pitch:
                owned[_PITCH:_K * len(self._ids):_K] = False
            delta[owned] = 0.0
        self._theta = np.clip(self._theta + delta, self._lo, self._hi)
        self._info = self._prior_info + cfg.forget * (h - self._prior_info)
        self._hb[:] = 0.0
        self._gb[:] = 0.0
        self._batch = 0
        self._steps += 1
        noise_changed = False
        for j in range(len(self._ids)):
            ring = self._noise_samples[j]
            if ring.count >= 30:
                scale = min(max(1.4826 * ring.median(), 1.0), 4.0)
                if abs(scale - self._noise[j]) > 0.05:
                    self._noise[j] = scale
                    noise_changed = True
        self._decide_convention()
        self._learned = self._snapshot()
        # Any change of the applied values goes to the estimator (the next batch is then
        # linearised where the estimator really stands); only yaw changes cost a rebuild,
        # and those come in steps of the yaw resolution.
        moved = bool((self._applied != before).any()) or noise_changed
        if not self._refine_active:  # (else the refinements count the quiet ones)
            settling = bool((np.abs(self._theta - estimate_before) > self._resolution).any())
            self._quiet_steps = 0 if settling else self._quiet_steps + 1
        return moved

    def _decide_convention(self) -> None:
        rss0, rss1 = self._rss
        if min(rss0, rss1) <= 0:
            return
        mix = self._theta[_MIX]
        other = "radial" if self.rig.distance_model == "axial" else "axial"
        if mix > 0.5 and rss0 >= self.config.ratio * rss1:
            self._findings["distance"] = (
                f"distance readings look {other} ({other} fits {rss0 / rss1:.0f}x better "
                f"than {self.rig.distance_model}): set distance_model = \"{other}\"")
        elif mix < 0.5 and rss1 >= self.config.ratio * rss0:
            self._findings.pop("distance", None)

    # --- helpers --------------------------------------------------------------------------
    def _zone_counts(self, estimator: BestEstimator, ev: FitEvidence) -> list[int]:
        z = self.rig.resolution
        sens = ev.zones[:ev.n] // z
        kept = ev.weight[:ev.n] > 0.0
        return [int(np.count_nonzero(kept & (sens == j))) for j in range(len(self._ids))]

    def _reset_sensor(self, j: int) -> None:
        """A discrete change of sensor ``j`` makes what was learned under the old one
        meaningless (the other sensor's values compensated for it too): start over."""
        self._quiet_steps = 0
        self._refine_job = None  # linearised under the old layout: worthless now
        # The column samples are single fits under the old layout: where they put the
        # target, and its mirror image, mean something else now.
        self._col_samples.clear()
        self._refine_quiet = 0
        self._applied_yaw = [0.0] * len(self._ids)
        self._theta[:] = 0.0
        self._applied = np.zeros(self._p)
        self._info = self._prior_info.copy()
        self._hb[:] = 0.0
        self._gb[:] = 0.0
        self._batch = 0
        self._rss[:] = 0.0

    def _snapshot(self) -> LearnedRig:
        try:
            cov = np.linalg.inv(self._info).astype(np.float64)
        except np.linalg.LinAlgError:
            cov = np.full((self._p, self._p), np.inf)
        # The inflation is for what the frames' correlated model errors make of the data's
        # information; before any step there is only the prior, as stated (inflated, a
        # still target's sigma jumped from 80 to 230 mm at the first learning frame and
        # a zone let it go).
        learned = self._steps > 0 or self._refine_active
        self._theta_cov = cov * (self.config.uncertainty_inflation**2 if learned else 1.0)
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        applied = self._theta.copy()  # what the estimator uses
        for j in range(len(self._ids)):
            band = self._band[j]
            if band is not None:
                self._roll[j] = self._roll_for(j, self._rows_reversed[j],
                                               self._cols_reversed[j])
        sensors = {}
        for j in range(len(self._ids)):
            # The yaw in use moves only in steps of the yaw resolution: each change rebuilds
            # the estimator's geometry.
            k = _K * j + _YAW
            if abs(float(applied[k]) - self._applied_yaw[j]) > self._resolution[_YAW]:
                self._applied_yaw[j] = float(applied[k])
            applied[k] = self._applied_yaw[j]
        self._applied = applied
        for j, sid in enumerate(self._ids):
            th = applied[_K * j:_K * j + _K]
            layout = ZoneLayout(self._rows_reversed[j], self._cols_reversed[j])
            sensors[sid] = LearnedSensor(
                layout=layout, roll_deg=self._roll[j], excess_mm=float(th[_EXCESS]),
                yaw_offset_deg=float(th[_YAW]), pitch_deg=float(th[_PITCH]),
                noise_factor=self._noise[j],
                sigma=tuple(float(v) for v in sd[_K * j:_K * j + _K]))  # type: ignore[arg-type]
        self._pitch_rad = np.radians(applied[_PITCH:_K * len(self._ids):_K])
        found = [self._roll_finding(j) or self._orientation_finding(j)
                 for j in range(len(self._ids))]
        findings = [f for f in found if f] + list(self._findings.values())
        if not self.learn_continuous:
            state = "checking"
        elif self._frames == 0:
            state = "waiting"
        else:
            state = "settled" if self._quiet_steps >= 2 else "learning"
        return LearnedRig(sensors, float(applied[_MIX]), float(sd[_MIX]), self._frames,
                          self._steps, tuple(findings), float(applied[_BIAS]),
                          float(sd[_BIAS]), state)

    def _roll_finding(self, j: int) -> str | None:
        """The sentence about a sensor rolled by 45 deg (with its layout's 180 and mirror),
        or None (no band, or the header already says so)."""
        if self._band[j] is None:
            return None
        pose = self.rig.sensors[j]
        layout = ZoneLayout(self._rows_reversed[j], self._cols_reversed[j])
        total, _mirrored = header_setting(layout, pose.roll_deg + self._roll[j])
        change = advice(layout, pose.roll_deg + self._roll[j], pose.roll_deg, pose.mirrored)
        if change is None:
            return None
        return (f"sensor {self._ids[j]} looks rolled by {total:+.0f} deg "
                f"({self._band_evidence[j]}): {change}")

    def _orientation_finding(self, j: int) -> str | None:
        """The sentence about sensor ``j``'s zone grid, or None when it runs as the header
        says (its ``mirrored`` and ``roll_deg``)."""
        pose = self.rig.sensors[j]
        layout = ZoneLayout(self._rows_reversed[j], self._cols_reversed[j])
        name = layout.orientation
        change = advice(layout, pose.roll_deg, pose.roll_deg, pose.mirrored)
        if change is None:
            return None
        evidence = self._rows_evidence[j]
        if self._cols_assumed[j] and not self._cols_done[j] and evidence is not None:
            return (f"sensor {self._ids[j]} looks turned over ({evidence}); which way "
                    "its columns run is checked on the target")
        ratio = self._cols_ratio[j]
        why = [f"{_orientation_phrase(name)} fits {ratio:.0f}x better"] if ratio else []
        evidence = self._rows_evidence[j]
        if evidence is not None:
            why.append(evidence)
        elif layout.columns_reversed != pose.mirrored:
            why.append(f"{'an image not mirrored' if pose.mirrored else 'a mirrored image'}"
                       " would fit the target as well, and the empty scene does not show "
                       "which way is up")
        what = MEANING[name]
        return (f"sensor {self._ids[j]} looks mounted {name.replace('_', ' ')} "
                f"({'; '.join(why)}): {what + ': ' if what else ''}{change}")

    @property
    def covariance(self) -> FloatArray:
        """Posterior covariance of the continuous parameters (P x P), inflated by
        :attr:`LearnerConfig.uncertainty_inflation`."""
        return self._theta_cov

    @property
    def frames_seen(self) -> int:
        """Frame pairs the learner has looked at (it changes when the covariance may)."""
        return self._frames

    @property
    def position_covariance(self) -> FloatArray | None:
        """What the parameters' uncertainty adds to a position's covariance (2 x 2, mm^2),
        as computed at the last learning frame (it changes slowly with the position); None
        before the first."""
        return self._position_cov


def _foreground(frame: ZoneFrame | None, sensor_id: str, background: BackgroundModel,
                resolution: int) -> NDArray[np.bool_] | None:
    """Zones of ``frame`` with a valid return nearer than the learned empty scene (None:
    no frame, or the scene not learned yet)."""
    limit = background.near_limit_mm(sensor_id, resolution)
    if frame is None or limit is None or frame.resolution != resolution:
        return None
    return np.asarray(frame.valid_mask() & (frame.distance_mm < limit))


def _nearest_group(distance_mm: FloatArray, candidates: NDArray[np.bool_], n: int,
                   depth_mm: float) -> NDArray[np.intp]:
    """Zones 8-connected to the nearest candidate zone, among the candidates within
    ``depth_mm`` of its distance (the target's silhouette, not what stands behind it)."""
    idx = np.flatnonzero(candidates)
    if idx.size == 0:
        return idx
    seed = int(idx[np.argmin(distance_mm[idx])])
    ok = candidates & (np.abs(distance_mm - distance_mm[seed]) <= depth_mm)
    seen = {seed}
    todo = [seed]
    while todo:
        k = todo.pop()
        r, c = divmod(k, n)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if 0 <= rr < n and 0 <= cc < n:
                    q = rr * n + cc
                    if ok[q] and q not in seen:
                        seen.add(q)
                        todo.append(q)
    return np.array(sorted(seen), dtype=np.intp)


def _orientation_phrase(name: str) -> str:
    return {"upright": "upright", "upside_down": "roll 180", "mirrored": "mirrored columns",
            "flipped": "reversed rows"}[name]
