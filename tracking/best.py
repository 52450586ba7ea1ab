"""Estimator ``best``: every zone of every sensor, fitted to a model of the cylinder.

Per frame pair:

1. **Zone selection.** A zone is dropped, with its reason, when it detected nothing or its
   ``target_status`` is not accepted (``status``), its ``range_sigma_mm`` is above the limit
   (``sigma``), it reports the learned empty scene (``background``), or, without a learned
   background, its hit point lies outside the tracked area (``out_of_frame``). Suspect
   zones (cone below the horizon, where board and floor returns merge into the target's
   pulse, or status 9) are ``unused`` when a sensor has enough clean ones.
2. **Initial guess.** Each sensor's used zones put points on the cylinder's near surface;
   their centroid pushed back by the radius is one guess per sensor, and with two sensors
   the two ranges are intersected as circles (law of cosines again, but with the radius).
   The tracker's prediction, when close, replaces it (warm start).
3. **Robust fit.** Gauss-Newton on the axis (x, y): residual = reported distance minus
   the continuous forward model :func:`tracking.cone.cone_integrate` (any roll and pitch;
   the sampled :func:`tracking.model.zone_returns` only with a known floor or
   ``BestConfig.sampled``), scaled by each
   zone's sigma; Huber weights (IRLS) on the first linearisation of a cold start, then
   Tukey's biweight, with Levenberg damping; Jacobian by forward differences in the same
   vectorised call. Zones the biweight gives no weight are ``outlier``. Clean zones that
   saw nothing near the guess push the fit away ("misses").
4. **Uncertainty and quality.** Covariance ``(J' W J)^-1`` scaled by the reduced chi-square
   when that exceeds 1; ``sigma_mm`` is the square root of its largest eigenvalue (the 1-sigma
   error along the worst direction). ``quality`` falls with the normalised residual, with
   ambient light and when only one sensor contributes.

"No target" is returned when no zone survives selection, or when the fit ends outside the
tracked area (the frame's boards or the floor must not become a target).

Speed (issue 8: <= 200 us per frame pair at 8x8, ``tof-tracker bench``): a small numpy
call costs about a microsecond here, so the hot path counts calls. The per-rig constants
(zone rays, the model's vectors in homogeneous, quantity-major form, horizon) are built
once in :class:`BestEstimator`; both sensors' zones are one fused array (zone ``i`` of
sensor ``j`` is row ``j * resolution + i``); each zone gets an integer selection key
(status, sigma, background, nothing, missing bits) and everything the selection decides
(reason codes, used zones, sigma factors, candidate empty zones, the explanation's reason
tuples) is cached per key pattern; the model integrates the cone only for the zones that
saw the target (the empty ones near the start only need their bearing gap and range), for
three homogeneous candidates ``[x, y, 1]`` in one product; the Jacobian is one 3 x 3
product; the pipeline gets the fields of the result (:meth:`BestEstimator.estimate_raw`)
and builds one :class:`TrackResult` per frame pair.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from tracking.adjustment import RigAdjustment, SensorAdjustment, convention_factor
from tracking.background import BackgroundModel
from tracking.body import MIN_PERSON_RADIUS_MM, LegsModel
from tracking.cone import ConeModel, ConeZones, cone_integrate
from tracking.cone import subset as cone_subset
from tracking.frames import VALID_STATUSES, TargetStatus, ZoneFrame
from tracking.geometry import Rig, local_axial_rays, rotation_matrix, zone_pitch_deg
from tracking.model import ZoneModel, below_horizon, zone_returns
from tracking.result import ZONE_REASONS, TrackResult, ZoneExplanation

NAME = "best"

FloatArray = NDArray[np.float64]

_ACCEPTED = np.zeros(256, dtype=bool)
_ACCEPTED[[int(s) for s in VALID_STATUSES]] = True
_ACCEPTED_WITH_SIGMA = _ACCEPTED.copy()
_ACCEPTED_WITH_SIGMA[int(TargetStatus.SIGMA_FAIL)] = True
"""Statuses ``best`` accepts: ST's valid ones, plus 3 (the chip's sigma check failed) when
the frame carries ``range_sigma_mm`` so that our own sigma limit applies instead."""
_MERGED = int(TargetStatus.VALID_MERGED_PULSE)

_CODE = {reason: i for i, reason in enumerate(ZONE_REASONS)}
USED, STATUS, SIGMA, BACKGROUND = _CODE["used"], _CODE["status"], _CODE["sigma"], \
    _CODE["background"]
OUTLIER, OUT_OF_FRAME, UNUSED, MISSING = _CODE["outlier"], _CODE["out_of_frame"], \
    _CODE["unused"], _CODE["missing"]
_NAMES = np.array(ZONE_REASONS, dtype=object)
"""Zone reasons are integer codes (index into ``ZONE_REASONS``) in the hot path."""

_K_ACCEPTED, _K_SIGMA, _K_BACKGROUND, _K_OUTSIDE = 1, 2, 4, 8
_K_SUSPECT, _K_MERGED_BIT, _K_BELOW_BIT, _K_NOTHING, _K_MISSING = 16, 32, 64, 128, 256
_K_UNSEEN = 512
_KEYS = 1024
"""Bits of a zone's selection key: status accepted, reported sigma above the limit, the
learned background, hit point outside the tracked area (no background yet), suspect
(merged pulse or below the horizon), merged pulse, below the horizon, no target detected,
no frame from the sensor, empty scene never seen (something stood there from the first
frame). Everything the selection decides follows from the key, so the decisions are
cached per key pattern (consecutive frames mostly share it)."""


def _status_keys(accepted: NDArray[np.bool_]) -> NDArray[np.uint16]:
    keys = np.where(accepted, _K_ACCEPTED, 0).astype(np.uint16)
    keys[_MERGED] |= _K_SUSPECT | _K_MERGED_BIT
    return keys


_STATUS_KEY = _status_keys(_ACCEPTED)
_STATUS_KEY_WITH_SIGMA = _status_keys(_ACCEPTED_WITH_SIGMA)


def _key_codes(suspect: int) -> NDArray[np.uint8]:
    """Reason code for each selection key (first failing check wins); zones that are only
    suspect get ``suspect``."""
    out = np.empty(_KEYS, dtype=np.uint8)
    for key in range(_KEYS):
        if key & _K_MISSING:
            out[key] = MISSING
        elif not key & _K_ACCEPTED or key & _K_NOTHING:
            out[key] = STATUS
        elif key & _K_SIGMA:
            out[key] = SIGMA
        elif key & _K_BACKGROUND:
            out[key] = BACKGROUND
        elif key & _K_OUTSIDE:
            out[key] = OUT_OF_FRAME
        elif key & _K_SUSPECT:
            out[key] = suspect
        else:
            out[key] = USED
    return out


_KEY_CODE = _key_codes(UNUSED)
"""Codes of a sensor with enough clean zones (or none): suspect zones are ``unused``."""
_KEY_CODE_NEEDY = _key_codes(USED)
"""Codes of a sensor with some but too few clean zones: its suspect zones are used."""


def _key_sigma_factors(merged: float, below: float) -> FloatArray:
    """Sigma multiplier for each selection key: merged pulse and below the horizon."""
    keys = np.arange(_KEYS)
    return np.where(keys & _K_MERGED_BIT, merged, 1.0) * np.where(keys & _K_BELOW_BIT,
                                                                   below, 1.0)


class _Selection(NamedTuple):
    """What the zone selection decides for one key pattern (fused rows)."""

    code: NDArray[np.uint8]  # (N,) reason codes, read-only
    idx: NDArray[np.intp]  # used zones
    sens: NDArray[np.intp]  # their sensor
    counts: list[int]  # used zones per sensor
    seen: list[int]  # sensors with used zones
    sigma_factor: FloatArray  # (n,) merged pulse / below the horizon
    rays: FloatArray  # (n, 2 * sensors): obs @ rays = per sensor the sums of d * ray
    empty: NDArray[np.bool_]  # (N,) clean zones that saw nothing or the background
    free: FloatArray  # (N,) their free share (nothing / background)
    reasons: dict[str, tuple[str, ...]]  # the reasons of ``code`` per sensor
    groups: tuple[tuple[NDArray[np.intp], ...], ...]
    """Per sensor, its used zones split where a column without one lies between them:
    positions into ``idx``; more than one group is more than one object in view."""
    several: bool
    """Some sensor has more than one group."""
    starts: NDArray[np.intp]
    """Where each sensor in ``seen`` begins in ``idx`` (for per-sensor reductions)."""
    unseen: NDArray[np.bool_]
    """(N,) zones whose empty scene was never seen (:meth:`BackgroundModel.unseen`)."""


class RawEstimate(NamedTuple):
    """:meth:`BestEstimator.estimate_raw`: the fields of a :class:`TrackResult` before it is
    built (the pipeline builds one result per frame pair, not two)."""

    valid: bool
    x_mm: float | None
    y_mm: float | None
    sigma_mm: float | None
    covariance_mm2: FloatArray | None
    degraded: bool
    quality: float
    flags: tuple[str, ...]
    zones: dict[str, ZoneExplanation]

    def result(self, t_s: float) -> TrackResult:
        """The estimator's own result at ``t_s``."""
        if not self.valid:
            return TrackResult.no_target(t_s, NAME, self.zones, self.flags, self.degraded)
        return TrackResult(
            t_s=t_s, estimator=NAME, valid=True, x_mm=self.x_mm, y_mm=self.y_mm,
            sigma_mm=self.sigma_mm, covariance_mm2=self.covariance_mm2,
            degraded=self.degraded, quality=self.quality, flags=self.flags, zones=self.zones,
            raw_x_mm=self.x_mm, raw_y_mm=self.y_mm)


@dataclass(frozen=True)
class BestConfig:
    """Knobs of the ``best`` estimator (defaults suit the paper's 1 m frame)."""

    max_sigma_mm: float = 30.0
    """Zones reporting a larger ``range_sigma_mm`` are dropped (reason ``sigma``)."""
    default_sigma_mm: float = 6.0
    """Per-zone noise assumed when a frame carries no ``range_sigma_mm``."""
    min_sigma_mm: float = 2.0
    merged_sigma_factor: float = 3.0
    """Sigma multiplier for status 9 (merged pulse) zones."""
    huber_k: float = 1.5
    tukey_c: float = 4.685
    """Biweight cut-off (in sigmas): zones beyond it get no weight and are ``outlier``."""
    min_scale: float = 0.5
    """Lower bound of the robust residual scale (in reported sigmas) that the biweight's
    cut-off is multiplied by; 1 uses the reported sigma alone."""
    empty_sigma_mm: float = 10.0
    """Scale of the penalty for a fit whose cylinder would fill a zone that saw nothing."""
    empty_free_nothing: float = 0.15
    """Share of a zone's width the target may fill while the zone still reports nothing:
    a sliver of a 50 % target under 1 m stays below detection (the simulator's noise-free
    frames showed zones 12 % covered reporting nothing)."""
    empty_free_background: float = 0.3
    """The same for a zone reporting its background: the background's peak stays the
    stronger one until the nearer target fills roughly a quarter to a third of the zone."""
    use_misses: bool = True
    """Let clean zones that report no target push the fit away (see ``_residuals``)."""
    min_clean_zones: int = 2
    """Per sensor, the number of clean zones (above the horizon, not merged) that makes
    the suspect ones (below the horizon or merged pulse) unnecessary. With no clean zone
    the suspect ones are not used either: a target also shows above the horizon."""
    below_horizon_sigma_factor: float = 3.0
    """Sigma multiplier for zones looking below the sensor's horizon, where floor returns
    merge into the target's pulse."""
    max_evaluations: int = 5
    """Model evaluations per fit (each one Gauss-Newton step with its own IRLS)."""
    irls_steps: int = 2
    """Reweighting steps on each linearisation (cheap: no model call)."""
    warm_evaluations: int = 3
    """The same from a warm start (the tracker's prediction, already near the answer)."""
    warm_radius_mm: float = 30.0
    """The tracker's prediction starts the fit (warm) when this close to the frame's own
    guess; farther, the frame's guess is the better start."""
    tolerance_mm: float = 0.05
    stop_step_mm: float = 2.0
    """A Gauss-Newton step shorter than this ends the fit (the model is smooth: the last
    step's own linearisation places the solution to a few hundredths of a millimetre)."""
    warm_stop_step_mm: float = 15.0
    """The same from a warm start, whose first linearisation already uses the biweight:
    usually one model call per frame in the pipeline."""
    polish_mm: tuple[float, ...] = ()
    """Spacings of optional final 5 x 5 pattern searches on the biweight cost (off by
    default: the continuous model has no ripple to settle)."""
    jacobian_step_mm: float = 1.0
    """Forward-difference step (3 mm at least for the sampled model, wider than its
    ripple)."""
    sampled: bool = False
    """Use the sampled sub-ray model even for level sensors (it is always used for pitched
    or rolled sensors and with a known floor)."""
    per_axis: int | None = None
    """Sub-rays per zone axis of the sampled model (None: 6 at 4x4, 4 at 8x8)."""
    min_zones: int = 2
    """Zones the fit must keep for a position from both sensors ..."""
    min_zones_single: int = 3
    """... and from one sensor alone (at 8x8; at 4x4 a zone covers four times the angle:
    2)."""
    merge_radii: float = 2.5
    """Groups of zones whose surface points lie within this many target radii are one
    object (a person's legs: the walk's 150 mm radius allows 375 mm)."""
    group_depth_mm: float = 250.0
    """Neighbouring columns of used zones whose ranges differ by more than this are two
    objects (the target is about its diameter deep)."""
    area_margin_mm: float = 25.0
    """A fitted axis may lie this far outside the sensors' x span (hit points may not)."""
    depth_factor: float = 1.1
    """The tracked area reaches ``depth_factor * baseline`` into the frame."""
    ambient_degraded_kcps: float = 8.0
    """Mean ``ambient_per_spad`` (kcps/SPAD) above which ``ambient_degraded`` is flagged."""
    floor_z_mm: float | None = None
    """World z of the floor when known (calibration); it blocks sub-rays that reach it."""
    legs: bool = True
    """For a person-sized target (``target_radius_mm`` >= 100 mm) also fit two legs
    (:mod:`tracking.body`) when both sensors see it ..."""
    legs_cost_ratio: float = 1.0
    """... and report them while their shape cost has recently been below this share of
    the cylinder's (:func:`tracking.body.shape_cost`, a running geometric mean over about
    twenty frames). Measured with the cylinder reported: on two legs the legs cost
    0.73-0.77 times the cylinder over a walk, on the walk's 150 mm cylinder 1.1-1.7
    times (the first few seconds, before the rig learner has settled, 0.85-1.0 both)."""


class _Fit(NamedTuple):
    x: float
    y: float
    cov: tuple[float, float, float]  # c00, c01, c11 (inf: not determined)
    residual_norm: FloatArray  # (n,) residual / sigma of the used zones at the solution
    outlier: NDArray[np.bool_]  # (n,) zones the biweight gives no weight
    chi2_reduced: float
    residual_all: FloatArray  # (M,) normalised residuals of all the fit's zones
    jacobian: FloatArray  # (2, M) their derivatives by x and y (mm^-1)
    weight: FloatArray  # (M,) biweight at the solution


class FitEvidence(NamedTuple):
    """The last valid fit of :meth:`BestEstimator.estimate_raw`, for :mod:`tracking.rig_learning`:
    what a learner needs to see how the residuals would move if the rig were different."""

    zones: NDArray[np.intp]
    """Fused rows of the fit's zones: the ``n`` that saw the target, then empty ones."""
    n: int
    residual: FloatArray
    """(M,) normalised residuals at the solution."""
    jacobian: FloatArray
    """(2, M) their derivatives by the axis' x and y (per mm)."""
    weight: FloatArray
    """(M,) the biweight at the solution (0: outlier)."""
    reading_mm: FloatArray
    """(n,) the target zones' readings as the chip gave them."""
    sigma_mm: FloatArray
    """(n,) the sigma the fit divided by."""
    reported_sigma_mm: FloatArray
    """(n,) the target zones' ``range_sigma_mm`` as the chip reported it."""
    x_mm: float
    y_mm: float
    code: NDArray[np.uint8]
    """(N,) every zone's reason code (index into :data:`tracking.result.ZONE_REASONS`)."""


class _Zones(NamedTuple):
    """The zones of one fit (fused rows: the used ones, then the empty ones near the start)
    and their model constants, built once per zone set and cached across frames."""

    zones: NDArray[np.intp]
    n: int
    """The first ``n`` zones saw the target; the others are the empty ones."""
    cone: ConeZones | None
    """The continuous model's constants of these zones (:func:`tracking.cone.subset`):
    homogeneous candidates ``[x, y, 1]`` times ``cone.rows`` are the projections
    :func:`tracking.cone.cone_integrate` reads."""
    sampled: ZoneModel | None
    origin: FloatArray  # (M, 2) optical centres (sampled model: range to the axis)


_PATTERN = np.vstack([
    np.stack(np.meshgrid(np.arange(-2.0, 3.0), np.arange(-2.0, 3.0)), -1).reshape(-1, 2),
    np.zeros((2, 2))])
"""5 x 5 pattern search offsets, padded to a multiple of the model's 3 candidates."""


def _solve2(h00: float, h01: float, h11: float, g0: float, g1: float
            ) -> tuple[float, float] | None:
    """``-(H + lambda I)^-1 g`` for a symmetric 2x2 ``H`` (Levenberg damping 1e-3 of its
    mean diagonal), by Cramer's rule; None when singular or not finite."""
    damp = 1e-3 * (h00 + h11) / 2.0 + 1e-9
    a, d = h00 + damp, h11 + damp
    det = a * d - h01 * h01
    if not math.isfinite(det) or abs(det) < 1e-300:
        return None
    x0 = -(d * g0 - h01 * g1) / det
    x1 = -(a * g1 - h01 * g0) / det
    if not (math.isfinite(x0) and math.isfinite(x1)):
        return None
    return x0, x1


def _column_medians(d: FloatArray, cols: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The distinct values of ``cols`` (sorted) and the median of ``d`` in each, as
    ``np.unique`` and ``np.median`` per column give them, in one sort."""
    order = np.lexsort((d, cols))
    cs, ds = cols[order], d[order]
    first = np.flatnonzero(np.concatenate([[True], cs[1:] != cs[:-1]]))
    count = np.diff(np.append(first, cs.size))
    return cs[first], (ds[first + (count - 1) // 2] + ds[first + count // 2]) / 2.0


def _weights(res: FloatArray, loss: str, k: float) -> FloatArray:
    """IRLS weights: Huber (1 inside k, k/|r| outside) or Tukey ((1 - (r/k)^2)^2, 0 beyond)."""
    if loss == "huber":
        return k / np.maximum(np.abs(res), k)
    u = np.minimum(res * res * (1.0 / (k * k)), 1.0)
    u = 1.0 - u
    return u * u


class BestEstimator:
    """The project's most accurate single-frame estimator (no state between calls
    besides caches of per-pattern constants)."""

    def __init__(self, rig: Rig, config: BestConfig | None = None,
                 adjustment: RigAdjustment | None = None) -> None:
        self.rig = rig
        self.config = config or BestConfig()
        self.adjustment = adjustment or RigAdjustment()
        self.last_fit: FitEvidence | None = None
        cfg = self.config
        z = rig.resolution
        self._z = z
        self._ids = tuple(p.id for p in rig.sensors)
        n_sensors = len(self._ids)
        self._n = n_sensors * z
        self._sensor_of = np.repeat(np.arange(n_sensors), z)
        adjust = [self.adjustment.of(p.id) for p in rig.sensors]
        layouts = [a.layout for a in adjust]
        below = np.concatenate([below_horizon(p, z, lay) for p, lay in
                                zip(rig.sensors, layouts, strict=True)]) if rig.sensors \
            else np.zeros(0, dtype=bool)
        self._above = ~below
        self._below_key = np.where(below, _K_SUSPECT | _K_BELOW_BIT, 0).astype(np.uint16)
        self._sigma_factor = _key_sigma_factors(cfg.merged_sigma_factor,
                                                cfg.below_horizon_sigma_factor)
        # The hit point of a reading: origin + distance * ray (x and y only).
        origins, units, el_all = [], [], []
        for p, lay in zip(rig.sensors, layouts, strict=True):
            az, el, _half = lay.angles_deg(z)
            local = local_axial_rays(az, el)
            posed = local @ rotation_matrix(0.0, p.pitch_deg, p.roll_deg).T
            el_all.append(posed[:, 2] / posed[:, 0])
            if rig.distance_model == "radial":
                local = local / np.linalg.norm(local, axis=-1, keepdims=True)
            unit = local @ p.rotation().T
            origins.append(np.broadcast_to(p.position_mm[:2], (z, 2)))
            units.append(unit[:, :2])
        self.zone_tan_elevation = np.concatenate(el_all) if el_all else np.zeros(0)
        """Per fused row, the tangent of the elevation of the zone's centre ray in its
        sensor's yaw-free frame (roll and pitch applied, up over forward): what a further
        pitch changes (tracking.adjustment)."""
        self._set_readings(adjust)
        self.zone_convention = np.concatenate(
            [convention_factor(z, lay, rig.distance_model) for lay in layouts]) \
            if layouts else np.zeros(0)
        """Per fused row, what a reading in the other distance convention is multiplied by
        to become one in the rig's (tracking.adjustment.convention_factor)."""
        self._origin = np.concatenate(origins) if origins else np.zeros((0, 2))
        self._unit = np.concatenate(units) if units else np.zeros((0, 2))
        # Per sensor, the sums of distance times ray over its zones in one product:
        # column 2j (2j + 1) holds the x (y) of sensor j's rays, zero elsewhere.
        self._ray_sums = np.zeros((self._n, 2 * n_sensors))
        for j in range(n_sensors):
            self._ray_sums[j * z:(j + 1) * z, 2 * j:2 * j + 2] = self._unit[j * z:(j + 1) * z]
        self._positions = [(float(p.position_mm[0]), float(p.position_mm[1]))
                           for p in rig.sensors]
        level = all(p.pitch_deg == 0.0 and p.roll_deg == 0.0 for p in rig.sensors)
        self._cone: ConeModel | None = None
        self._sampled: ZoneModel | None = None
        radius = rig.target_radius_mm
        reach = (radius + 80.0) / radius  # empty zones within R + 80 mm of the start count
        self._reach = reach
        # Per fused row, the bearing of the zone's centre ray from its sensor's yaw, in
        # zone widths: objects are told apart where a bearing column has no used zone.
        bearing = [np.degrees(np.arctan2(*(local_axial_rays(*lay.angles_deg(z)[:2])
                                           @ p.rotation().T)[:, 1::-1].T)) - p.yaw_deg
                   for p, lay in zip(rig.sensors, layouts, strict=True)]
        self._bearing_col = np.round(np.concatenate(bearing) / zone_pitch_deg(z), 3) \
            if bearing else np.zeros(0)
        if cfg.floor_z_mm is None and not cfg.sampled and rig.sensors:
            self._cone = ConeModel.build(rig.sensors, z, radius, layouts)
            # The start's reach test in one product: s_lo, s_hi (< reach: the cylinder
            # comes within R + 80 mm of the zone's bearings) and minus the distances along
            # the edges (< 0: in front), as (3, 4N).
            self._gap_rows = np.ascontiguousarray(self._cone.reach_rows.reshape(3, -1))
            self._gap_limit = np.array([[reach], [reach], [0.0], [0.0]])
            h = cfg.jacobian_step_mm
        else:
            self._sampled = ZoneModel.concat(
                [ZoneModel.build(p, z, cfg.per_axis, cfg.floor_z_mm, lay, columns=level)
                 for p, lay in zip(rig.sensors, layouts, strict=True)])
            h = max(cfg.jacobian_step_mm, 3.0)
        self._h = h
        self._legs = LegsModel(rig.sensors, z, layouts, rig.distance_model) \
            if cfg.legs and radius >= MIN_PERSON_RADIUS_MM and len(rig.sensors) == 2 \
            else None
        # [r0; r1; r2] (residuals at the point and the two forward differences) ->
        # [r0; dr/dx; dr/dy] in one product.
        self._jacobian = np.array([[1.0, 0.0, 0.0], [-1.0 / h, 1.0 / h, 0.0],
                                   [-1.0 / h, 0.0, 1.0 / h]])
        pitch_rad = math.radians(zone_pitch_deg(z))
        self._free_nothing = cfg.empty_free_nothing * pitch_rad
        self._free_background = cfg.empty_free_background * pitch_rad
        keys = np.arange(_KEYS)
        # Zones that saw nothing or only the background (from a sensor that sent a frame),
        # and the share of their width the target may fill unseen.
        self._empty_of_key = ((keys & (_K_NOTHING | _K_BACKGROUND)) != 0) \
            & ((keys & _K_MISSING) == 0)
        self._free_of_key = np.where(keys & _K_NOTHING, self._free_nothing,
                                     self._free_background)
        self._min_single = cfg.min_zones_single if z == 64 else min(cfg.min_zones_single, 2)
        self._reason_cache: dict[bytes, tuple[str, ...]] = {}
        self._zone_sets: dict[tuple[int, bytes], _Zones] = {}
        self._used_sets: dict[bytes, ConeZones] = {}
        """The pieces' part of ``_zone_sets`` by the zones that saw the target."""
        self._selections: dict[bytes, _Selection] = {}
        self._restrictions: dict[tuple[bytes, bytes], _Selection] = {}
        self._groupings: dict[bytes, tuple[tuple[tuple[NDArray[np.intp], ...], ...], bool,
                                           NDArray[np.intp]]] = {}
        # The limit applies to the reported sigma raised to min_sigma_mm.
        self._sigma_limit = cfg.max_sigma_mm if cfg.min_sigma_mm <= cfg.max_sigma_mm \
            else -math.inf
        self._zeros = np.zeros(z)
        self._zeros_u8 = np.zeros(z, dtype=np.uint8)
        self._default_sigma = np.full(z, cfg.default_sigma_mm)
        self._never = np.full(z, np.inf)
        xs = [p.x_mm for p in rig.sensors] or [0.0]
        ys = [p.y_mm for p in rig.sensors] or [0.0]
        depth = max(rig.baseline_mm, 1.0) * cfg.depth_factor
        self.area_mm = (min(xs) - cfg.area_margin_mm, min(ys) - cfg.area_margin_mm,
                        max(xs) + cfg.area_margin_mm, max(ys) + depth)
        # Hit points must lie between the sensors: the side boards stand just outside.
        self.points_area_mm = (min(xs), min(ys), max(xs), max(ys) + depth)

    def _set_readings(self, adjust: list[SensorAdjustment]) -> None:
        """Readings of the target zones become a level, upright sensor's: d * scale -
        excess (pitch, convention and the material's range excess, tracking.adjustment);
        sigma * noise."""
        z = self._z
        self._adjusted = not self.adjustment.is_identity
        self._reading_scale = np.concatenate(
            [a.reading_scale(z, self.rig.distance_model,
                             self.zone_tan_elevation[j * z:(j + 1) * z])
             for j, a in enumerate(adjust)]) if adjust else np.zeros(0)
        self._reading_offset = np.repeat([a.excess_mm for a in adjust], z)
        self._sigma_bias = np.repeat([a.sigma_bias for a in adjust], z)
        self._biased = any(a.sigma_bias != 0.0 for a in adjust)
        self._noise = np.repeat([a.noise_factor for a in adjust], z) * self._reading_scale

    def with_readings(self, adjustment: RigAdjustment) -> BestEstimator:
        """This estimator with other reading corrections (excess, pitch, convention mix,
        noise) but the same layouts and poses: a shallow copy that shares every geometric
        constant and cache, so the rig learner can try or apply them without a rebuild.
        ValueError when the layouts differ (those need a new estimator)."""
        for p in self.rig.sensors:
            if adjustment.of(p.id).layout != self.adjustment.of(p.id).layout:
                raise ValueError(f"sensor {p.id!r}: a different zone layout needs a new "
                                 "estimator")
        other = copy.copy(self)
        other.adjustment = adjustment
        other.last_fit = None
        if self._legs is not None:  # its own shape preference: trial fits leave ours be
            other._legs = copy.copy(self._legs)
        other._set_readings([adjustment.of(p.id) for p in self.rig.sensors])
        return other

    def continue_from(self, previous: BestEstimator) -> None:
        """Carry what ``previous`` knew about the target's shape (the two-leg model's
        preference and last legs, :mod:`tracking.body`) over to this estimator, built for
        a rig the learner changed: a rebuild must not send a person back to a cylinder."""
        if self._legs is not None and previous._legs is not None \
                and self._legs is not previous._legs:
            self._legs.continue_from(previous._legs)

    # ------------------------------------------------------------------------------
    def _zone_set(self, zones: NDArray[np.intp], n: int) -> _Zones:
        """Model constants of the chosen zones (fused rows; the first ``n`` saw the
        target), cached: consecutive frames mostly use the same zones."""
        packed = (n, zones.tobytes())
        found = self._zone_sets.get(packed)
        if found is not None:
            return found
        if len(self._zone_sets) > 256:
            self._zone_sets.clear()
        origin = self._origin[zones]
        if self._cone is not None:
            axial = self.rig.distance_model == "axial"
            target = zones[:n]
            used = self._used_sets.get(target.tobytes())
            if used is None:
                if len(self._used_sets) > 256:
                    self._used_sets.clear()
                used = self._used_sets[target.tobytes()] = cone_subset(self._cone, target, n,
                                                                       axial)
            cone = cone_subset(self._cone, zones, n, axial, used)
            out = _Zones(zones, n, cone, None, origin)
        else:
            assert self._sampled is not None
            out = _Zones(zones, n, None, self._sampled.subset(zones), origin)
        self._zone_sets[packed] = out
        return out

    def _predict(self, zs: _Zones, cand: FloatArray
                 ) -> tuple[FloatArray, NDArray[np.bool_], FloatArray, FloatArray]:
        """Forward model of a zone set for homogeneous candidates ``cand`` (K, 3) rows
        ``[x, y, 1]``: predicted distance of the first ``n`` zones (K, n; meaningless where
        not ``found``), ``found`` (K, n), and ``gap`` and range to the axis of all (K, M;
        see :func:`tracking.cone.cone_integrate`)."""
        radius = self.rig.target_radius_mm
        n = zs.n
        if zs.cone is not None:
            return cone_integrate(zs.cone, cand @ zs.cone.rows, n, radius)
        assert zs.sampled is not None
        xy = cand[:, :2]
        pred, _sig, miss, depth = zone_returns(zs.sampled, xy, radius, self.rig.distance_model)
        rng = np.hypot(*(xy[:, None, :] - zs.origin[None]).transpose(2, 0, 1))
        pred = pred[:, :n]
        return pred, ~np.isnan(pred), 1.0 + (miss - depth) / radius, rng

    def _near_start(self, x: float, y: float) -> NDArray[np.bool_]:
        """Zones (fused rows) whose cone passes within the radius plus 80 mm of the axis at
        (x, y), in front of the sensor."""
        if self._cone is not None:
            proj = (np.array([x, y, 1.0]) @ self._gap_rows).reshape(4, -1)
            return np.logical_and.reduce(proj < self._gap_limit, axis=0)
        assert self._sampled is not None
        sub = self._sampled
        rel = np.array([x, y])[None, None, :] - sub.origin_xy[:, None, :]
        along = np.sum(rel * sub.e_xy, axis=-1)
        across2 = np.where(along > 0, np.sum(rel * rel, axis=-1) - along**2, np.inf)
        gap = np.sqrt(np.clip(across2.min(axis=1), 0.0, 1e12)) / self.rig.target_radius_mm
        return np.asarray(gap < self._reach)

    def _inside(self, x: float, y: float) -> bool:
        x0, y0, x1, y1 = self.area_mm
        return x0 <= x <= x1 and y0 <= y <= y1

    def _initial_guess(self, sensors: list[int], centroids: list[tuple[float, float]]
                       ) -> tuple[float, float]:
        """Axis guess from each sensor's surface points (centroid pushed back by R), the
        first two sensors' ranges intersected as circles."""
        radius = self.rig.target_radius_mm
        guesses = []
        for j, (cx, cy) in zip(sensors, centroids, strict=True):
            ox, oy = self._positions[j]
            rng = math.hypot(cx - ox, cy - oy)
            f = (rng + radius) / max(rng, 1e-9)
            guesses.append(((ox + (cx - ox) * f, oy + (cy - oy) * f), rng + radius, (ox, oy)))
        if len(guesses) == 1:
            return guesses[0][0]
        (ga, ra, oa), (gb, rb, ob) = guesses[0], guesses[1]
        bx, by = ob[0] - oa[0], ob[1] - oa[1]
        c = math.hypot(bx, by)
        mid = ((ga[0] + gb[0]) / 2.0, (ga[1] + gb[1]) / 2.0)
        cos_t = (ra * ra + c * c - rb * rb) / (2 * ra * c) if c > 0 else 2.0
        if not -1.0 < cos_t < 1.0:
            return mid
        ex, ey = bx / c, by / c
        nx, ny = -ey, ex
        if (mid[0] - oa[0]) * nx + (mid[1] - oa[1]) * ny < 0:
            nx, ny = -nx, -ny  # the solution on the side the points are on
        sin_t = math.sqrt(1.0 - cos_t * cos_t)
        return (oa[0] + ra * (cos_t * ex + sin_t * nx), oa[1] + ra * (cos_t * ey + sin_t * ny))

    def _residuals(self, zs: _Zones, obs: FloatArray, inv_sigma: FloatArray,
                   free: FloatArray, cand: FloatArray) -> FloatArray:
        """Normalised residuals, shape (K, M), for homogeneous candidates ``cand`` (K, 3).

        The first ``len(obs)`` zones reported the target: ``(d - f(p)) / sigma``; a zone the
        candidate does not reach counts as predicted ``d + miss + 30 mm`` (it pulls toward
        the zones that see the target). The remaining zones reported no target or only
        their background ("misses"): a candidate whose cylinder reaches ``depth`` into their
        cone costs ``(depth - free * range) / empty_sigma_mm`` when positive: a zone keeps
        reporting nothing (or the stronger background behind) until the target fills a
        share of its width (``free``, radians of the zone's width at the target's range).
        """
        n = zs.n
        radius = self.rig.target_radius_mm
        pred, found, gap, rng = self._predict(zs, cand)
        res = (obs - pred) * inv_sigma
        if np.count_nonzero(found) < found.size:
            miss = (np.maximum(gap[:, :n], 1.0) * -radius + (radius - 30.0)) * inv_sigma
            res = np.where(found, res, miss)
        if gap.shape[1] == n:
            return res
        depth = radius - np.minimum(gap[:, n:], 1.0) * radius
        empty = np.minimum(free * rng[:, n:] - depth, 0.0) * (1.0 / self.config.empty_sigma_mm)
        return np.concatenate([res, empty], axis=1)

    def _fit(self, zs: _Zones, obs: FloatArray, sigma: FloatArray, free: FloatArray,
             start: tuple[float, float], warm: bool = False) -> _Fit:
        """Gauss-Newton on the axis position with IRLS on a local linearisation.

        Each model evaluation (one vectorised call at the point and two forward
        differences) gives residuals ``r0`` and Jacobian ``J`` as the rows of
        ``B = [r0; J']``; the robust weights are then iterated on ``r0 + J d = [1, d] B``
        without touching the model, each step solving with the 3 x 3 ``B W B'`` (its
        corner is ``J'WJ``, its edge ``J'W r0``). Huber weights on the first linearisation
        of a cold start, Tukey's biweight after (zero weight for zones biased by something
        else in the same pulse). Steps are damped (Levenberg) and capped at 150 mm. A
        ``warm`` start (the tracker's prediction) uses the biweight from the start.
        """
        cfg = self.config
        n = obs.shape[0]
        inv_sigma = 1.0 / sigma
        x, y = start
        h = self._h
        basis = self._zeros[:0].reshape(3, 0)
        d0 = d1 = 0.0
        huber = not warm
        stop = cfg.warm_stop_step_mm if warm else cfg.stop_step_mm
        irls = 1 if warm else cfg.irls_steps
        for _call in range(cfg.warm_evaluations if warm else cfg.max_evaluations):
            cand = np.array([[x, y, 1.0], [x + h, y, 1.0], [x, y + h, 1.0]])
            # rows: r0, dr/dx, dr/dy
            basis = self._jacobian @ self._residuals(zs, obs, inv_sigma, free, cand)
            loss, k = ("huber", cfg.huber_k) if huber else ("tukey", cfg.tukey_c)
            if not huber and cfg.min_scale < 1.0 and n >= 4:
                # Robust scale of the residuals (MAD), between min_scale and 1 reported
                # sigma: a zone far off its neighbours' consistency is rejected even when
                # the chip's own sigma is generous (a pulse merged with a board behind).
                dev = np.abs(basis[0, :n])
                dev.sort()
                mad = 0.7413 * float(dev[(n - 1) // 2] + dev[n // 2])  # 1.4826 median
                k *= min(max(mad, cfg.min_scale), 1.0)
            d0 = d1 = 0.0
            lin = basis[0]
            for step_no in range(irls):  # IRLS on the linearisation
                w = _weights(lin, loss, k)
                (_, g0, g1), (_, h00, h01), (_, _, h11) = ((basis * w) @ basis.T).tolist()
                step = _solve2(h00, h01, h11, g0, g1)  # (J'WJ + lambda I) d = -J'W r0
                if step is None:
                    break
                moved = math.hypot(step[0] - d0, step[1] - d1)
                d0, d1 = step
                if moved < cfg.tolerance_mm or step_no + 1 == irls:
                    break
                lin = np.array([1.0, d0, d1]) @ basis
            size = math.hypot(d0, d1)
            if size > 150.0:
                d0, d1 = d0 * 150.0 / size, d1 * 150.0 / size
            x, y = x + d0, y + d1
            if size < stop and not huber:
                break
            huber = False  # from the second linearisation on: reject what does not fit

        # Residuals at the solution from the last linearisation (the step was small).
        res = np.array([1.0, d0, d1]) @ basis
        if cfg.polish_mm:
            x, y, polished = self._polish(zs, obs, inv_sigma, free, x, y)
            if polished is not None:
                res = polished
        # Covariance from the biweight at the solution with the plain cut-off (not the
        # robust scale of the fit): a fit on one or two zones must not look precise.
        w = _weights(res, "tukey", cfg.tukey_c)
        (_, _, _), (_, h00, h01), (_, _, h11) = ((basis * w) @ basis.T).tolist()
        wn = w[:n]
        rn = res[:n]
        kept = int(np.count_nonzero(wn))
        chi2 = float(wn @ (rn * rn)) / max(kept - 2, 1)
        h00 += 1e-9
        h11 += 1e-9
        det = h00 * h11 - h01 * h01
        if det > 0 and math.isfinite(det):
            f = max(1.0, chi2) / det
            cov = (h11 * f, -h01 * f, h00 * f)
        else:
            cov = (math.inf, math.inf, math.inf)
        return _Fit(x, y, cov, rn, np.abs(rn) >= cfg.tukey_c, chi2, res, basis[1:], w)

    def _legs_fit(self, zs: _Zones, obs: FloatArray, sigma: FloatArray, free: FloatArray,
                  cylinder: _Fit) -> _Fit | None:
        """Two legs (:mod:`tracking.body`) fitted from the cylinder's position, as a
        :class:`_Fit`, when they have explained the zones better in the recent frames
        (``legs_cost_ratio``, :meth:`tracking.body.LegsModel.prefer`); None otherwise."""
        assert self._legs is not None
        cfg = self.config
        n = zs.n
        legs = self._legs.fit(zs.zones, n, obs, sigma, free, (cylinder.x, cylinder.y),
                              tukey_c=cfg.tukey_c, empty_sigma_mm=cfg.empty_sigma_mm)
        if not self._legs.prefer(legs, cylinder.residual_all, n, cfg.legs_cost_ratio,
                                 cfg.tukey_c):
            return None
        return _Fit(legs.x, legs.y, legs.cov, legs.residual,
                    np.abs(legs.residual) >= cfg.tukey_c, legs.chi2_reduced,
                    legs.residual_all, legs.jacobian, legs.weight)

    def _polish(self, zs: _Zones, obs: FloatArray, inv_sigma: FloatArray,
                free: FloatArray, x: float, y: float
                ) -> tuple[float, float, FloatArray | None]:
        """Pattern search on the biweight cost around the Gauss-Newton solution (for the
        sampled model's ripple). Returns the best point and its residuals."""
        k = self.config.tukey_c
        best = None
        for spacing in self.config.polish_mm:
            cand = np.column_stack([np.array([x, y]) + _PATTERN * spacing,
                                    np.ones(_PATTERN.shape[0])])
            res = self._residuals(zs, obs, inv_sigma, free, cand)
            a = np.minimum(np.abs(res), k)
            cost = np.sum(1.0 - (1.0 - (a / k) ** 2) ** 3, axis=1)  # Tukey rho / (k^2/6)
            i = int(np.argmin(cost))
            x, y, best = float(cand[i, 0]), float(cand[i, 1]), res[i]
        return x, y, best

    # ------------------------------------------------------------------------------
    def estimate(self, frames: Mapping[str, ZoneFrame | None], t_s: float,
                 background: BackgroundModel | None = None,
                 hint_xy_mm: tuple[float, float] | None = None) -> TrackResult:
        """One position (or no target) from the latest frame of each sensor.

        ``hint_xy_mm`` (the tracker's prediction) starts the fit when it lies within
        ``warm_radius_mm`` of the guess from this frame's zones; when the fit from there
        keeps no zone, it is redone from the guess.
        """
        return self.estimate_raw(frames, background, hint_xy_mm).result(t_s)

    def estimate_raw(self, frames: Mapping[str, ZoneFrame | None],
                     background: BackgroundModel | None = None,
                     hint_xy_mm: tuple[float, float] | None = None) -> RawEstimate:
        """:meth:`estimate` without building the :class:`TrackResult`; a valid fit's
        :class:`FitEvidence` is left in ``last_fit`` (None otherwise)."""
        cfg = self.config
        self.last_fit = None
        z = self._z
        n_sensors = len(self._ids)
        dists: list[FloatArray] = []
        sigs: list[FloatArray] = []
        limits: list[FloatArray] = []
        codes: list[NDArray[np.uint8]] = []  # statuses, then target counts
        nbs: list[NDArray[np.uint8]] = []
        missing: list[int] = []
        unlearned: list[int] = []
        unseen: list[tuple[int, NDArray[np.bool_]]] = []
        no_sigma: list[int] = []
        ambient: list[float] = []
        for j, sid in enumerate(self._ids):
            frame = frames.get(sid)
            if frame is None:
                missing.append(j)
                dists.append(self._zeros)
                codes.append(self._zeros_u8)
                nbs.append(self._zeros_u8)
                sigs.append(self._default_sigma)
                limits.append(self._never)
                continue
            dist_j = frame.distance_mm
            if dist_j.shape[0] != z:
                raise ValueError(f"sensor {sid!r} sent {dist_j.shape[0]} zones, the rig "
                                 f"is configured for {z}")
            dists.append(dist_j)
            codes.append(frame.target_status)
            nbs.append(frame.nb_target_detected)
            if frame.range_sigma_mm is None:
                no_sigma.append(j)
                sigs.append(self._default_sigma)
            else:
                sigs.append(frame.range_sigma_mm)
            limit = background.near_limit_mm(sid, z) if background is not None else None
            if limit is None:
                unlearned.append(j)
                limit = self._never
            limits.append(limit)
            if background is not None:
                mask = background.unseen(sid, z)
                if mask is not None:
                    unseen.append((j, mask))
            if frame.ambient_per_spad is not None:
                ambient.append(float(np.add.reduce(frame.ambient_per_spad)) / z)
        # Both sensors' zones as one fused array per quantity (two concatenations).
        dist, sigma, limit_mm = np.concatenate(dists + sigs + limits).reshape(3, -1)
        status, nb = np.concatenate(codes + nbs).reshape(2, -1)
        # One key per zone (bits: accepted status, sigma above the limit, background,
        # outside the tracked area, suspect, nothing detected, missing), from which a
        # cached table gives every decision of the selection.
        # Status 3 is the chip's own sigma check failing: with the reported sigma we
        # apply our own limit instead (a small target far away is weak but well placed).
        key = _STATUS_KEY_WITH_SIGMA[status]
        for j in no_sigma:
            key[j * z:(j + 1) * z] = _STATUS_KEY[status[j * z:(j + 1) * z]]
        key |= self._below_key
        np.bitwise_or(key, _K_NOTHING, out=key, where=nb == 0)
        np.bitwise_or(key, _K_SIGMA, out=key, where=sigma > self._sigma_limit)
        np.bitwise_or(key, _K_BACKGROUND, out=key, where=dist >= limit_mm)  # empty scene
        if unlearned:  # no background yet: hit points must lie inside the tracked area
            zone_mask = np.zeros(self._n, dtype=bool)
            for j in unlearned:
                zone_mask[j * z:(j + 1) * z] = True
            pts = self._origin + dist[:, None] * self._unit
            x0, y0, x1, y1 = self.points_area_mm
            out = zone_mask & ~((pts[:, 0] >= x0) & (pts[:, 0] <= x1)
                                & (pts[:, 1] >= y0) & (pts[:, 1] <= y1))
            key |= out * np.uint16(_K_OUTSIDE)
        for j, mask in unseen:
            np.bitwise_or(key[j * z:(j + 1) * z], _K_UNSEEN, out=key[j * z:(j + 1) * z],
                          where=mask)
        for j in missing:
            key[j * z:(j + 1) * z] = _K_MISSING
        packed = key.tobytes()
        sel = self._selections.get(packed)
        if sel is None:
            sel = self._select(key, packed)
        amb_flag = bool(ambient) and max(ambient) > cfg.ambient_degraded_kcps
        base_flags: tuple[str, ...] = ("ambient_degraded",) if amb_flag else ()
        idx = sel.idx
        if idx.size == 0:
            return RawEstimate(False, None, None, None, None, bool(missing), 0.0,
                               ("no_target", *base_flags), self._explain_cached(sel, None))

        reading = obs = dist[idx]
        if self._adjusted:
            obs = obs * self._reading_scale[idx] - self._reading_offset[idx]
            if self._biased:
                obs = obs - self._sigma_bias[idx] * sigma[idx]
        groups = self._split_by_depth(sel, obs)
        if groups is not sel.groups or sel.several:
            groups = self._merge_near(sel, groups, obs)
        if any(len(g) > 1 for g in groups):
            choice, multiple = self._choose_groups(sel, groups, obs, hint_xy_mm)
            sel = self._restricted(sel, groups, choice)
            idx = sel.idx
            reading = obs = dist[idx]
            if self._adjusted:
                obs = obs * self._reading_scale[idx] - self._reading_offset[idx]
                if self._biased:
                    obs = obs - self._sigma_bias[idx] * sigma[idx]
            if multiple:
                base_flags = (*base_flags, "multiple_targets")
        sigma_used = np.maximum(sigma[idx], cfg.min_sigma_mm) * sel.sigma_factor
        if self._adjusted:
            sigma_used = sigma_used * self._noise[idx]
        # Per sensor: the centroid of its used zones' surface points (origin + d * ray).
        sums = (obs @ sel.rays).tolist()
        seen, counts = sel.seen, sel.counts
        centroids = [(self._positions[j][0] + sums[2 * j] / counts[j],
                      self._positions[j][1] + sums[2 * j + 1] / counts[j]) for j in seen]
        start = self._initial_guess(seen, centroids)
        warm = False
        if hint_xy_mm is not None and math.hypot(hint_xy_mm[0] - start[0],
                                                 hint_xy_mm[1] - start[1]) < cfg.warm_radius_mm:
            start, warm = (float(hint_xy_mm[0]), float(hint_xy_mm[1])), True
        zones = idx
        free = self._zeros[:0]
        if cfg.use_misses:
            # Zones that saw nothing, or only the background, above the horizon; only those
            # whose cone passes within the radius plus 80 mm of the start can matter.
            near = (sel.empty & self._near_start(*start)).nonzero()[0]
            if near.size:
                zones = np.concatenate([idx, near])
                free = sel.free[near]
        zs = self._zone_set(zones, idx.size)
        fit = self._fit(zs, obs, sigma_used, free, start, warm)
        n_out = int(np.count_nonzero(fit.outlier))
        if warm and n_out == idx.size:  # a poor prediction: start again from the guess
            fit = self._fit(zs, obs, sigma_used, free,
                            self._initial_guess(seen, centroids), False)
            n_out = int(np.count_nonzero(fit.outlier))
        legs = False
        if self._legs is not None and len(seen) == 2:
            two = self._legs_fit(zs, obs, sigma_used, free, fit)
            if two is not None:
                fit, legs = two, True
                n_out = int(np.count_nonzero(fit.outlier))
        outlier = fit.outlier
        code = sel.code
        if n_out:
            code = code.copy()
            code[idx[outlier]] = OUTLIER
        resid = np.full(self._n, np.nan)
        resid[idx] = fit.residual_norm * sigma_used
        x, y = fit.x, fit.y
        kept_zones = idx.size - n_out
        if n_out:
            contributing = int(np.count_nonzero(np.bincount(sel.sens[~outlier],
                                                            minlength=n_sensors)))
        else:
            contributing = len(seen)
        # A zone or two of one sensor is a board edge the background missed, a reflection:
        # a position needs a target's worth of zones.
        too_few = kept_zones < (cfg.min_zones if contributing > 1 else self._min_single)
        if not self._inside(x, y) or contributing == 0 or too_few:
            code = np.where(code == USED, np.uint8(OUT_OF_FRAME), code)
            return RawEstimate(False, None, None, None, None, bool(missing), 0.0,
                               ("no_target", *base_flags), self._explain(code, resid, seen))
        flags = (*base_flags, "two_legs") if legs else base_flags
        single = contributing < 2
        if single:
            flags = (*flags, "single_sensor")
        # finite: residuals come from the linearisation
        kept = fit.residual_norm[~outlier] if n_out else fit.residual_norm
        rms_norm = math.sqrt(float(kept @ kept) / kept.size) if kept.size else 10.0
        if self._adjusted:  # against the chip's own sigma, not the learned noise
            rms_norm *= float(np.add.reduce(self._noise[idx] / self._reading_scale[idx])) \
                / idx.size  # np.mean's sum and division, without its overhead
        quality = 1.0 / (1.0 + max(0.0, rms_norm - 1.0) ** 2 / 4.0)
        quality *= 1.0 - n_out / idx.size  # zones the model could not explain
        if ambient:
            quality *= 1.0 / (1.0 + (max(ambient) / (2.0 * cfg.ambient_degraded_kcps)) ** 2)
        if single:
            quality *= 0.5
        c00, c01, c11 = fit.cov
        # Largest eigenvalue of the symmetric 2x2 covariance.
        top = 0.5 * (c00 + c11) + math.sqrt(0.25 * (c00 - c11) ** 2 + c01 * c01)
        sigma_mm = math.sqrt(max(top, 0.0)) if math.isfinite(top) else math.inf
        cov = np.array([[c00, c01], [c01, c11]])
        cov.setflags(write=False)
        self.last_fit = FitEvidence(zs.zones, idx.size, fit.residual_all, fit.jacobian,
                                    fit.weight, reading, sigma_used, sigma[idx], x, y, code)
        return RawEstimate(True, x, y, sigma_mm, cov, single or amb_flag or bool(missing),
                           min(max(quality, 0.0), 1.0), flags,
                           self._explain_cached(sel, resid) if not n_out
                           else self._explain(code, resid, seen))

    def _select(self, key: NDArray[np.uint16], packed: bytes) -> _Selection:
        """The selection's decisions for one key pattern (see :class:`_Selection`)."""
        cfg = self.config
        z = self._z
        n_sensors = len(self._ids)
        code = _KEY_CODE[key]
        idx = (code == USED).nonzero()[0]
        counts = np.bincount(self._sensor_of[idx], minlength=n_sensors).tolist()
        # A merged pulse mixes the target with something within ~60 cm, and below the
        # horizon the floor's returns join the target's pulse: such zones are only used
        # (with a larger sigma) when a sensor has too few clean zones. The target is taller
        # than the sensors are high, so it shows above the horizon too: a sensor with no
        # clean zone sees the floor or a board, not the target.
        needy = [j for j, c in enumerate(counts) if 0 < c < cfg.min_clean_zones]
        for j in needy:
            code[j * z:(j + 1) * z] = _KEY_CODE_NEEDY[key[j * z:(j + 1) * z]]
        if needy:
            idx = (code == USED).nonzero()[0]
            counts = np.bincount(self._sensor_of[idx], minlength=n_sensors).tolist()
        code.setflags(write=False)
        empty = self._empty_of_key[key] & self._above
        free = self._free_of_key[key]
        sel = _Selection(code, idx, self._sensor_of[idx], counts,
                         [j for j, c in enumerate(counts) if c],
                         self._sigma_factor[key[idx]], self._ray_sums[idx], empty, free,
                         {sid: self._reasons(code, j) for j, sid in enumerate(self._ids)},
                         *self._grouping(idx, counts), (key & _K_UNSEEN) != 0)
        if len(self._selections) > 1024:  # the same few patterns recur frame after frame
            self._selections.clear()
        self._selections[packed] = sel
        return sel

    def _grouping(self, idx: NDArray[np.intp], counts: list[int]
                  ) -> tuple[tuple[tuple[NDArray[np.intp], ...], ...], bool, NDArray[np.intp]]:
        """The ``groups``, ``several`` and ``starts`` fields of a :class:`_Selection`,
        cached by the used zones (they follow from ``idx`` alone, and selection patterns
        that differ only in zones the fit does not use share them)."""
        packed = idx.tobytes()
        found = self._groupings.get(packed)
        if found is not None:
            return found
        groups = self._groups(idx)
        starts = np.cumsum([0, *counts])[:-1][np.asarray(counts) > 0].astype(np.intp)
        if len(self._groupings) > 1024:
            self._groupings.clear()
        out = self._groupings[packed] = (groups, any(len(g) > 1 for g in groups), starts)
        return out

    def _groups(self, idx: NDArray[np.intp]) -> tuple[tuple[NDArray[np.intp], ...], ...]:
        """:attr:`_Selection.groups` for the used zones ``idx`` (fused rows)."""
        out: list[tuple[NDArray[np.intp], ...]] = []
        sens = self._sensor_of[idx]
        for j in range(len(self._ids)):
            pos = np.flatnonzero(sens == j)
            if pos.size == 0:
                out.append(())
                continue
            cols = self._bearing_col[idx[pos]]
            order = np.argsort(cols, kind="stable")
            breaks = np.flatnonzero(np.diff(cols[order]) > 1.5) + 1
            out.append(tuple(np.sort(part) for part in np.split(pos[order], breaks)))
        return tuple(out)

    def _split_by_depth(self, sel: _Selection, obs: FloatArray
                        ) -> tuple[tuple[NDArray[np.intp], ...], ...]:
        """:attr:`_Selection.groups` further split where neighbouring columns of a group
        lie more than ``group_depth_mm`` apart in range: a person standing behind the
        target, seen in the next column."""
        limit = self.config.group_depth_mm
        # Used zones are sorted by fused row, so each sensor's are one block of ``obs``:
        # its spread in two reductions, and nothing more unless it exceeds the limit.
        if not sel.seen:
            return sel.groups
        spread = np.maximum.reduceat(obs, sel.starts) - np.minimum.reduceat(obs, sel.starts)
        if float(spread.max()) <= limit:
            return sel.groups
        out = list(sel.groups)
        changed = False
        for j, groups in zip(sel.seen, (sel.groups[j] for j in sel.seen), strict=True):
            if spread[sel.seen.index(j)] <= limit:
                continue
            parts: list[NDArray[np.intp]] = []
            split = False
            for pos in groups:
                d = obs[pos]
                if pos.size < 2 or float(d.max() - d.min()) <= limit:
                    parts.append(pos)
                    continue
                cols = self._bearing_col[sel.idx[pos]]
                ucols, med = _column_medians(d, cols)
                cuts = np.flatnonzero(np.abs(np.diff(med)) > limit)
                if cuts.size == 0:
                    parts.append(pos)
                    continue
                split = True
                edges = [ucols[0] - 1, *ucols[cuts].tolist(), ucols[-1]]
                for lo, hi in itertools.pairwise(edges):
                    parts.append(pos[(cols > lo) & (cols <= hi)])
            if split:
                out[j] = tuple(parts)
                changed = True
        return tuple(out) if changed else sel.groups

    def _merge_near(self, sel: _Selection, groups: tuple[tuple[NDArray[np.intp], ...], ...],
                    obs: FloatArray) -> tuple[tuple[NDArray[np.intp], ...], ...]:
        """Groups of one sensor whose surface centroids lie within ``merge_radii`` target
        radii of each other are one object: a person's two legs, a target whose middle
        zone dropped out."""
        limit = self.config.merge_radii * self.rig.target_radius_mm
        out = list(groups)
        for j, parts in enumerate(groups):
            if len(parts) < 2:
                continue
            ox, oy = self._positions[j]
            cents = []
            for pos in parts:
                sums = obs[pos] @ sel.rays[pos][:, 2 * j:2 * j + 2]
                cents.append((ox + float(sums[0]) / pos.size, oy + float(sums[1]) / pos.size))
            merged: list[list[int]] = [[0]]
            for k in range(1, len(parts)):  # groups are in column order
                last = merged[-1][-1]
                if math.hypot(cents[k][0] - cents[last][0], cents[k][1] - cents[last][1]) \
                        <= limit:
                    merged[-1].append(k)
                else:
                    merged.append([k])
            if len(merged) < len(parts):
                out[j] = tuple(np.sort(np.concatenate([parts[k] for k in m])) for m in merged)
        return tuple(out)

    def _restricted(self, sel: _Selection, groups: tuple[tuple[NDArray[np.intp], ...], ...],
                    choice: tuple[int, ...]) -> _Selection:
        """The selection with only the chosen group of each sensor used (-1: none); the
        other groups' zones become ``unused``. Cached by the zones kept."""
        parts = [groups[j][g] for j, g in enumerate(choice) if g >= 0]
        keep = np.sort(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.intp)
        key = (sel.code.tobytes(), keep.tobytes())
        found = self._restrictions.get(key)
        if found is not None:
            return found
        idx = sel.idx[keep]
        code = sel.code.copy()
        dropped = np.setdiff1d(sel.idx, idx)
        code[dropped] = UNUSED
        code.setflags(write=False)
        counts = np.bincount(self._sensor_of[idx], minlength=len(self._ids)).tolist()
        out = _Selection(code, idx, self._sensor_of[idx], counts,
                         [j for j, c in enumerate(counts) if c], sel.sigma_factor[keep],
                         sel.rays[keep], sel.empty, sel.free,
                         {sid: self._reasons(code, j) for j, sid in enumerate(self._ids)},
                         *self._grouping(idx, counts), sel.unseen)
        if len(self._restrictions) > 512:
            self._restrictions.clear()
        self._restrictions[key] = out
        return out

    def _choose_groups(self, sel: _Selection,
                       groups_of: tuple[tuple[NDArray[np.intp], ...], ...], obs: FloatArray,
                       hint: tuple[float, float] | None) -> tuple[tuple[int, ...], bool]:
        """Which group of each sensor is the target, when some sensor sees more than one
        object; and whether another, disjoint choice is a second plausible target inside
        the tracked area (``multiple_targets``).

        Each pairing's initial guess (the two ranges intersected, as for one target) must
        lie inside the tracked area and in the direction each group is seen from: the
        wrong pairing of two objects puts the guess where neither sensor looks. Near the
        tracker's prediction is preferred, but an object that appeared in front of the
        learned empty scene goes before one standing where the empty scene was never
        seen (it stood there from the first frame: it may be part of the scene; once it
        is not the target, the background learns it)."""
        radius = self.rig.target_radius_mm
        options: list[list[int]] = [list(range(len(g))) or [-1] for g in groups_of]
        centroids: dict[tuple[int, int], tuple[float, float]] = {}
        for j, groups in enumerate(groups_of):
            ox, oy = self._positions[j]
            for g, pos in enumerate(groups):
                sums = obs[pos] @ sel.rays[pos][:, 2 * j:2 * j + 2]
                centroids[(j, g)] = (ox + float(sums[0]) / pos.size,
                                     oy + float(sums[1]) / pos.size)
        unseen = {key: float(np.mean(sel.unseen[sel.idx[pos]]))
                  for key, pos in ((jg, groups_of[jg[0]][jg[1]]) for jg in centroids)}
        scored: list[tuple[float, tuple[int, ...], tuple[float, float]]] = []
        stale: set[tuple[int, ...]] = set()
        for choice in itertools.product(*options):
            seen = [j for j, g in enumerate(choice) if g >= 0]
            if not seen:
                continue
            cents = [centroids[(j, choice[j])] for j in seen]
            guess = self._initial_guess(seen, cents)
            score = 0.0
            for j, (cx, cy) in zip(seen, cents, strict=True):
                ox, oy = self._positions[j]
                seen_at = math.atan2(cy - oy, cx - ox)
                guess_at = math.atan2(guess[1] - oy, guess[0] - ox)
                diff = math.degrees(math.remainder(guess_at - seen_at, 2 * math.pi))
                score += diff * diff
                score += ((math.hypot(guess[0] - ox, guess[1] - oy) - radius
                           - math.hypot(cx - ox, cy - oy)) / 30.0) ** 2
            score /= len(seen)
            if len(seen) < len(groups_of):
                score += 25.0  # one sensor alone: only when no pairing fits
            if not self._inside(*guess):
                score += 1e4
            if max(unseen[(j, choice[j])] for j in seen) > 0.5:
                stale.add(tuple(choice))
            scored.append((score, tuple(choice), guess))
        scored.sort(key=lambda item: item[0])
        fresh = [c for c in scored if c[0] < 100.0 and c[1] not in stale]
        chosen = fresh[0] if fresh and scored[0][1] in stale else scored[0]
        if hint is not None:
            near = [c for c in (fresh or scored) if c[0] < 100.0
                    and math.hypot(c[2][0] - hint[0], c[2][1] - hint[1]) < 250.0]
            if near:
                chosen = min(near, key=lambda c: math.hypot(c[2][0] - hint[0],
                                                            c[2][1] - hint[1]))
        second = any(c[0] < 100.0 and all(a != b for a, b in zip(c[1], chosen[1],
                                                                 strict=True))
                     and math.hypot(c[2][0] - chosen[2][0], c[2][1] - chosen[2][1]) > 2 * radius
                     for c in scored if c is not chosen)
        return chosen[1], second

    def _explain_cached(self, sel: _Selection, resid: FloatArray | None
                        ) -> dict[str, ZoneExplanation]:
        """:meth:`_explain` for a selection's own codes (no outlier): reasons cached."""
        z = self._z
        seen = sel.seen
        return {sid: ZoneExplanation(sid, reasons, None if resid is None or j not in seen
                                     else resid[j * z:(j + 1) * z])
                for j, (sid, reasons) in enumerate(sel.reasons.items())}

    def _reasons(self, code: NDArray[np.uint8], j: int) -> tuple[str, ...]:
        """Sensor ``j``'s reason strings for the codes (cached: few patterns recur)."""
        z = self._z
        part = code[j * z:(j + 1) * z]
        packed = part.tobytes()
        reasons = self._reason_cache.get(packed)
        if reasons is None:
            if len(self._reason_cache) > 4096:
                self._reason_cache.clear()
            reasons = self._reason_cache[packed] = tuple(_NAMES[part].tolist())
        return reasons

    def _explain(self, code: NDArray[np.uint8], resid: FloatArray | None,
                 with_residuals: list[int] | tuple[int, ...]) -> dict[str, ZoneExplanation]:
        """Per sensor: one reason per zone and, for sensors with used zones, residuals."""
        z = self._z
        return {sid: ZoneExplanation(sid, self._reasons(code, j),
                                     None if resid is None or j not in with_residuals
                                     else resid[j * z:(j + 1) * z])
                for j, sid in enumerate(self._ids)}
