"""Rig calibration from known spots: orientation, range offset and scale, yaw, baseline, radius.

The paper blames its remaining y-shift on missing calibration. With the target placed at
known spots (truth lines of a recording), the zone distances that see the target are
predicted by the ``best`` forward model for a candidate rig, and the rig's parameters are
fitted by robust least squares (scipy's ``least_squares`` with a soft-L1 loss). The result
corrects a rig (:meth:`Calibration.apply`), the zone layout the estimator reads
(:meth:`Calibration.adjustment`) and each frame's distances (:meth:`correct_frame`:
``d' = scale * d + offset``).

A calibration must not fail silently (issue 13: a 551 mm baseline and a 235 mm radius were
written without a word). So:

* **Orientation first** (:func:`choose_orientations`): each sensor's zone grid is tried the
  four ways it can run (:data:`tracking.layout.ORIENTATIONS`) at the known spots; the one
  whose readings fit the target several times better is taken. For a vertical target,
  reversed rows change little, so a layout keeps the header's rows unless they fit
  clearly worse.
* **Priors** keep what the spots cannot tell where the header put it: the baseline (a tape
  measure is good to about a centimetre, ``BASELINE_PRIOR_MM``) and the radius
  (``RADIUS_PRIOR``; a shared range offset and the radius trade against each other, so
  the offsets carry the target's range excess and the radius stays near the header's).
* **Plausibility** (:func:`check_plausible`): a fit whose baseline or radius lies far from
  the header's, whose yaw, scale or offset is beyond what a mounting error does, whose
  residuals lie far above the readings' noise, or whose leave-one-spot-out error is large,
  is refused with the reasons; ``tof-tracker calibrate`` then writes nothing.
* **Leave one spot out** (:func:`leave_one_spot_out`): the fit is repeated without each
  spot and the estimator run on that spot's frames; the error there is what a calibration
  is worth at a spot it has not seen.

No I/O here: ``to_dict``/``from_dict`` give plain data that ``app`` writes as TOML.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracking.adjustment import RigAdjustment, SensorAdjustment
from tracking.frames import TargetStatus, ZoneFrame
from tracking.geometry import DISTANCE_MODELS, DistanceModel, Rig
from tracking.layout import ORIENTATIONS, ZoneLayout
from tracking.model import ZoneModel, below_horizon, zone_returns

FloatArray = NDArray[np.float64]

FORMAT_VERSION = 1

BASELINE_PRIOR_MM = 20.0
"""Prior standard deviation of the baseline around the header's (a measured distance)."""
RADIUS_PRIOR = 0.2
"""Prior standard deviation of the target radius, as a share of the header's."""
SCALE_PRIOR = 0.03
"""Prior standard deviation of each sensor's range scale around 1."""


@dataclass(frozen=True)
class Limits:
    """What :func:`check_plausible` accepts (beyond: the fit is refused)."""

    baseline_share: float = 0.05
    """Baseline within this share of the header's (47 mm for the paper's rig)."""
    radius_range: tuple[float, float] = (0.5, 2.0)
    """Radius between these multiples of the header's."""
    max_yaw_deg: float = 10.0
    scale_range: tuple[float, float] = (0.9, 1.1)
    max_offset_mm: float = 150.0
    max_noise_ratio: float = 5.0
    """Residual RMS after the fit at most this many times the readings' median sigma."""
    max_loso_mm: float = 30.0
    """Leave-one-spot-out position error (RMS over the spots) at most this."""


@dataclass(frozen=True)
class SensorCorrection:
    """Correction of one sensor: ``d' = scale * d + offset_mm``; yaw added to the pose;
    ``orientation`` the way its zone grid runs (:data:`tracking.layout.ORIENTATIONS`)."""

    offset_mm: float = 0.0
    scale: float = 1.0
    yaw_deg: float = 0.0
    orientation: str = "upright"
    roll_deg: float = 0.0
    """Added to the pose's roll (a sensor rolled by 45 or 135 deg in its bracket)."""


@dataclass(frozen=True)
class Calibration:
    """Everything ``calibrate`` fits; identity by default."""

    sensors: Mapping[str, SensorCorrection] = field(default_factory=dict)
    baseline_mm: float | None = None
    target_radius_mm: float | None = None
    distance_model: DistanceModel | None = None
    loso_error_mm: float | None = None
    """Leave-one-spot-out position error of the fit (RMS, mm): how far off a spot the fit
    did not see came out; the pipeline adds it to every position's sigma."""

    def apply(self, rig: Rig) -> Rig:
        """The corrected rig: yaw offsets, sensor two moved along the baseline, radius."""
        poses = []
        first = rig.sensors[0] if rig.sensors else None
        for i, pose in enumerate(rig.sensors):
            corr = self.sensors.get(pose.id, SensorCorrection())
            new = replace(pose, yaw_deg=pose.yaw_deg + corr.yaw_deg,
                          roll_deg=pose.roll_deg + corr.roll_deg)
            if i == 1 and self.baseline_mm is not None and first is not None:
                dx, dy = pose.x_mm - first.x_mm, pose.y_mm - first.y_mm
                length = math.hypot(dx, dy) or 1.0
                k = self.baseline_mm / length
                new = replace(new, x_mm=first.x_mm + dx * k, y_mm=first.y_mm + dy * k)
            poses.append(new)
        return Rig(sensors=tuple(poses), resolution=rig.resolution,
                   target_radius_mm=self.target_radius_mm or rig.target_radius_mm,
                   distance_model=self.distance_model or rig.distance_model)

    def adjustment(self) -> RigAdjustment:
        """The zone layouts the estimator reads the sensors' grids with."""
        return RigAdjustment({sid: SensorAdjustment(ZoneLayout.named(c.orientation))
                              for sid, c in self.sensors.items()})

    def correct_frame(self, frame: ZoneFrame) -> ZoneFrame:
        """The frame with corrected distances (zones without a target stay as they are)."""
        corr = self.sensors.get(frame.sensor_id)
        if corr is None or (corr.offset_mm == 0.0 and corr.scale == 1.0):
            return frame
        has = frame.nb_target_detected > 0
        dist = np.where(has, np.maximum(frame.distance_mm * corr.scale + corr.offset_mm, 0.0),
                        frame.distance_mm)
        return replace(frame, distance_mm=dist)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (the ``[calibration]`` TOML document of ``tof-tracker calibrate``)."""
        sensors: dict[str, Any] = {}
        for sid, c in self.sensors.items():
            entry: dict[str, Any] = {"offset_mm": round(c.offset_mm, 3),
                                     "scale": round(c.scale, 6), "yaw_deg": round(c.yaw_deg, 4)}
            if c.orientation != "upright":
                entry["orientation"] = c.orientation
            if c.roll_deg:
                entry["roll_deg"] = round(c.roll_deg, 3)
            sensors[sid] = entry
        out: dict[str, Any] = {"version": FORMAT_VERSION, "sensors": sensors}
        if self.baseline_mm is not None:
            out["baseline_mm"] = round(self.baseline_mm, 3)
        if self.target_radius_mm is not None:
            out["target_radius_mm"] = round(self.target_radius_mm, 3)
        if self.distance_model is not None:
            out["distance_model"] = self.distance_model
        if self.loso_error_mm is not None:
            out["loso_error_mm"] = round(self.loso_error_mm, 2)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Calibration:
        """Inverse of :meth:`to_dict`; ValueError naming the bad key otherwise."""
        if data.get("version", FORMAT_VERSION) != FORMAT_VERSION:
            raise ValueError(f"calibration version {data.get('version')!r} is not "
                             f"{FORMAT_VERSION}; run tof-tracker calibrate again")
        sensors: dict[str, SensorCorrection] = {}
        for sid, entry in dict(data.get("sensors", {})).items():
            try:
                sensors[str(sid)] = SensorCorrection(
                    float(entry.get("offset_mm", 0.0)), float(entry.get("scale", 1.0)),
                    float(entry.get("yaw_deg", 0.0)), str(entry.get("orientation", "upright")),
                    float(entry.get("roll_deg", 0.0)))
            except (TypeError, ValueError, AttributeError):
                raise ValueError(f"calibration sensors.{sid}: offset_mm, scale and yaw_deg "
                                 "must be numbers") from None
            if not 0.5 <= sensors[str(sid)].scale <= 2.0:
                raise ValueError(f"calibration sensors.{sid}.scale must be 0.5-2.0")
            if sensors[str(sid)].orientation not in ORIENTATIONS:
                raise ValueError(f"calibration sensors.{sid}.orientation must be one of "
                                 f"{', '.join(ORIENTATIONS)}")
        model = data.get("distance_model")
        if model is not None and model not in DISTANCE_MODELS:
            raise ValueError(f"calibration distance_model must be 'axial' or 'radial', "
                             f"got {model!r}")

        def num(key: str) -> float | None:
            v = data.get(key)
            if v is None:
                return None
            if isinstance(v, bool) or not isinstance(v, int | float) or v <= 0:
                raise ValueError(f"calibration {key} must be a positive number, got {v!r}")
            return float(v)

        return cls(sensors, num("baseline_mm"), num("target_radius_mm"), model,
                   num("loso_error_mm"))


@dataclass(frozen=True)
class Sample:
    """Zones of one frame that saw the target, with the known target position."""

    sensor_id: str
    zones: NDArray[np.intp]
    distance_mm: FloatArray
    truth_xy_mm: tuple[float, float]
    sigma_mm: FloatArray | None = None


@dataclass(frozen=True)
class CalibrationReport:
    """The fit and its residuals (mm) before and after, per distance model."""

    calibration: Calibration
    rms_before_mm: float
    rms_after_mm: float
    n_zones: int
    rms_by_model_mm: Mapping[str, float]
    best_model: DistanceModel
    noise_mm: float = math.nan
    """Median reported sigma of the zones fitted (what the residuals compare with)."""


_PARAMS_PER_SENSOR = 3  # offset, log scale, yaw


def _unpack(theta: FloatArray, ids: Sequence[str], fit_baseline: bool, fit_radius: bool,
            base: Rig, orientations: Mapping[str, str]) -> tuple[Calibration, Rig]:
    sensors = {}
    for i, sid in enumerate(ids):
        off, log_scale, yaw = theta[i * 3:(i + 1) * 3]
        sensors[sid] = SensorCorrection(float(off), float(math.exp(log_scale)), float(yaw),
                                        orientations.get(sid, "upright"))
    k = len(ids) * _PARAMS_PER_SENSOR
    baseline = float(theta[k]) if fit_baseline else None
    radius = float(theta[k + int(fit_baseline)]) if fit_radius else None
    cal = Calibration(sensors, baseline, radius, base.distance_model)
    return cal, cal.apply(base)


def _residuals(theta: FloatArray, samples: Sequence[Sample], ids: Sequence[str],
               base: Rig, fit_baseline: bool, fit_radius: bool, per_axis: int | None,
               orientations: Mapping[str, str]) -> FloatArray:
    cal, rig = _unpack(theta, ids, fit_baseline, fit_radius, base, orientations)
    models = {p.id: ZoneModel.build(p, rig.resolution, per_axis,
                                    layout=ZoneLayout.named(orientations.get(p.id, "upright")))
              for p in rig.sensors}
    out = []
    for s in samples:
        corr = cal.sensors[s.sensor_id]
        obs = s.distance_mm * corr.scale + corr.offset_mm
        pred, _sig, miss, _d = zone_returns(models[s.sensor_id].subset(s.zones),
                                            np.array([s.truth_xy_mm]), rig.target_radius_mm,
                                            rig.distance_model)
        value = np.where(np.isnan(pred[0]), obs + miss[0] + 30.0, pred[0])
        out.append(obs - value)
    k = len(ids) * _PARAMS_PER_SENSOR
    prior = [float(theta[i * 3 + 1]) / SCALE_PRIOR for i in range(len(ids))]
    if fit_baseline:
        prior.append((float(theta[k]) - base.baseline_mm) / BASELINE_PRIOR_MM)
    if fit_radius:
        r0 = base.target_radius_mm
        prior.append((float(theta[k + int(fit_baseline)]) - r0) / (RADIUS_PRIOR * r0))
    out.append(np.array(prior))
    return np.concatenate(out) if out else np.zeros(0)


def fit_calibration(rig: Rig, samples: Sequence[Sample], *, fit_baseline: bool = True,
                    fit_radius: bool = True, per_axis: int | None = None,
                    orientations: Mapping[str, str] | None = None,
                    models: Sequence[DistanceModel] = DISTANCE_MODELS) -> CalibrationReport:
    """Least-squares calibration from target zones at known spots, for each distance model
    in ``models`` (the one with the smaller residual wins), with the sensors' grids read in
    ``orientations`` (default upright; see :func:`choose_orientations`).

    Needs at least two spots seen by each sensor (offset, scale and yaw per sensor would
    otherwise trade off against each other).
    """
    ids = [p.id for p in rig.sensors]
    orientations = dict(orientations or {})
    if not samples:
        raise ValueError("no frames with the target at a known spot: the recording needs "
                         "truth lines with positions")
    for sid in ids:
        spots = {s.truth_xy_mm for s in samples if s.sensor_id == sid}
        if len(spots) < 2:
            raise ValueError(f"sensor {sid!r} saw the target at {len(spots)} known spot(s); "
                             "calibration needs at least 2 (4 or more spread over the frame "
                             "is better)")
    reports: dict[str, tuple[Calibration, float, float]] = {}
    for model in models:
        base = replace(rig, distance_model=model)
        theta0 = np.zeros(len(ids) * _PARAMS_PER_SENSOR + int(fit_baseline) + int(fit_radius))
        if fit_baseline:
            theta0[len(ids) * 3] = rig.baseline_mm
        if fit_radius:
            theta0[-1] = rig.target_radius_mm
        args = (samples, ids, base, fit_baseline, fit_radius, per_axis, orientations)
        before = _residuals(theta0, *args)[:-_n_priors(ids, fit_baseline, fit_radius)]
        theta = _solve(theta0, args)
        after = _residuals(theta, *args)[:-_n_priors(ids, fit_baseline, fit_radius)]
        cal, _ = _unpack(theta, ids, fit_baseline, fit_radius, base, orientations)
        reports[model] = (cal, _rms(before), _rms(after))
    best: DistanceModel = min(models, key=lambda m: reports[m][2])
    cal, _, rms_after = reports[best]
    before_configured = reports[rig.distance_model][1] if rig.distance_model in reports \
        else reports[best][1]
    n = sum(int(s.zones.size) for s in samples)
    sig = [s.sigma_mm for s in samples if s.sigma_mm is not None]
    noise = float(np.median(np.concatenate(sig))) if sig else math.nan
    return CalibrationReport(cal, before_configured, rms_after, n,
                             {m: reports[m][2] for m in models}, best, noise)


def _n_priors(ids: Sequence[str], fit_baseline: bool, fit_radius: bool) -> int:
    return len(ids) + int(fit_baseline) + int(fit_radius)


def _rms(r: FloatArray) -> float:
    return float(np.sqrt(np.mean(r**2))) if r.size else float("nan")


def _solve(theta0: FloatArray, args: tuple[Any, ...]) -> FloatArray:
    def fun(theta: FloatArray) -> FloatArray:
        return _residuals(theta, *args)

    from scipy.optimize import least_squares

    # Bounds a little wider than check_plausible's limits: the robust loss makes the
    # priors' pull linear far out, and a shared offset with the radius is a valley the fit
    # could otherwise slide down (a 388 mm radius with -350 mm offsets fits as well as
    # 50 mm with 0); a fit that ends at a bound is then refused, not written.
    _samples, ids, base, fit_baseline, fit_radius, *_rest = args
    lo = np.full(theta0.shape, -np.inf)
    hi = np.full(theta0.shape, np.inf)
    for i in range(len(ids)):
        lo[i * 3:i * 3 + 3] = (-250.0, math.log(0.8), -20.0)
        hi[i * 3:i * 3 + 3] = (250.0, math.log(1.25), 20.0)
    k = len(ids) * _PARAMS_PER_SENSOR
    if fit_baseline:
        lo[k], hi[k] = 0.9 * base.baseline_mm, 1.1 * base.baseline_mm
    if fit_radius:
        lo[-1], hi[-1] = 0.4 * base.target_radius_mm, 2.5 * base.target_radius_mm
    # A robust loss: a few zones that caught the floor or a board must not pull the fit.
    sol = least_squares(fun, np.clip(theta0, lo, hi), bounds=(lo, hi), loss="soft_l1",
                        f_scale=10.0, diff_step=1e-4, x_scale="jac", max_nfev=200)
    return np.asarray(sol.x)


def samples_from_frames(rig: Rig, frames: Sequence[ZoneFrame],
                        truth: Sequence[tuple[float, float] | None],
                        background: Any = None,
                        orientations: Mapping[str, str] | None = None) -> list[Sample]:
    """Pick, per frame, the zones that saw the target cleanly; ``truth[i]`` is frame i's spot.

    Kept: status 5 or 6, not background, looking above the horizon (below it the floor's
    returns merge into the target's pulse; which zones those are depends on the way the
    grid runs, ``orientations``), and near the range a target at the known spot would have
    (chosen without the rig's yaw, which calibration may have to correct, and allowing for
    a target read up to 150 mm beyond its surface).
    """
    orientations = orientations or {}
    ids = {p.id for p in rig.sensors}
    below = {p.id: below_horizon(p, rig.resolution,
                                 ZoneLayout.named(orientations.get(p.id, "upright")))
             for p in rig.sensors}
    out = []
    for frame, spot in zip(frames, truth, strict=True):
        if spot is None or frame.sensor_id not in ids:
            continue
        pose = rig.sensor(frame.sensor_id)
        ok = np.isin(frame.target_status, [int(TargetStatus.VALID),
                                           int(TargetStatus.VALID_NO_WRAP_CHECK)])
        ok &= (frame.nb_target_detected > 0) & ~below[frame.sensor_id]
        if background is not None and background.is_learned(frame.sensor_id):
            ok &= ~background.background_mask(frame)
        # Near the range a target at the spot would have (whatever the yaw): the surface is
        # |spot - sensor| - R away, and an axial distance is at most that.
        expected = float(np.hypot(spot[0] - pose.x_mm, spot[1] - pose.y_mm)) \
            - rig.target_radius_mm
        with np.errstate(invalid="ignore"):
            near = (frame.distance_mm > expected * 0.87 - 40.0) \
                & (frame.distance_mm < expected * 1.03 + 150.0)
        idx = np.flatnonzero(ok & near)
        if idx.size:
            sigma = None if frame.range_sigma_mm is None else frame.range_sigma_mm[idx]
            out.append(Sample(frame.sensor_id, idx, frame.distance_mm[idx], spot, sigma))
    return out


@dataclass(frozen=True)
class OrientationChoice:
    """The layout chosen for each sensor and the evidence: robust residual RMS (mm) per
    orientation, and how many times worse the best one with the other columns fits."""

    orientations: Mapping[str, str]
    rms_mm: Mapping[str, Mapping[str, float]]
    ratio: Mapping[str, float]


def choose_orientations(rig: Rig, frames: Sequence[ZoneFrame],
                        truth: Sequence[tuple[float, float] | None], background: Any = None,
                        ratio: float = 2.0) -> OrientationChoice:
    """Each sensor's zone-grid orientation from the known spots.

    For each sensor and each of :data:`tracking.layout.ORIENTATIONS` the zones are chosen
    and predicted at the true positions (the sensor's range offset removed as the median
    residual); the robust scatter (1.4826 MAD) of what is left, averaged over the spots,
    compares them. Reversed columns
    put the target at the mirror image and fit far worse when it is wrong; reversed rows
    only change which zones look below the horizon, so the header's rows stay unless the
    others fit ``ratio`` times better.

    The orientations are absolute: the way the chip's grid runs against ST's order
    (:mod:`tracking.geometry`), whatever the header's ``mirrored`` says, so a calibration
    keeps its meaning when the header is corrected, and the pipeline uses it as it is.
    The header's ``mirrored`` only decides which layout of a pair stands when the spots
    cannot tell (mirrored instead of upright, flipped instead of upside down).
    """
    choice: dict[str, str] = {}
    rms: dict[str, dict[str, float]] = {}
    ratios: dict[str, float] = {}
    for pose in rig.sensors:
        own = [(f, t) for f, t in zip(frames, truth, strict=True) if f.sensor_id == pose.id]
        scores: dict[str, float] = {}
        for name in ORIENTATIONS:
            layout = ZoneLayout.named(name)
            samples = samples_from_frames(rig, [f for f, _ in own], [t for _, t in own],
                                          background, {pose.id: name})
            if not samples:
                scores[name] = math.inf
                continue
            model = ZoneModel.build(pose, rig.resolution, layout=layout)
            per_spot: dict[tuple[float, float], list[FloatArray]] = {}
            for s in samples:
                pred, _sig, miss, _d = zone_returns(model.subset(s.zones),
                                                    np.array([s.truth_xy_mm]),
                                                    rig.target_radius_mm, rig.distance_model)
                per_spot.setdefault(s.truth_xy_mm, []).append(
                    s.distance_mm - np.where(np.isnan(pred[0]), s.distance_mm + miss[0] + 30.0,
                                             pred[0]))
            everything = np.concatenate([np.concatenate(v) for v in per_spot.values()])
            offset = float(np.median(everything))
            # Mean over the spots of each spot's robust scatter: a wrong orientation shows
            # at the spots off the sensor's axis, and those must not be outvoted.
            scores[name] = float(np.mean([
                1.4826 * np.median(np.abs(np.concatenate(v) - offset))
                for v in per_spot.values()])) + 1.0
        rms[pose.id] = scores
        # Columns first: each pair of layouts shares its columns; within a pair the
        # header's layout (upright, or mirrored when its ``mirrored`` says so) or the
        # header's turned by 180 deg (upside down; flipped for a mirrored header) stands
        # unless the other fits several times better.
        header, header_turned, alt, alt_turned = \
            ("mirrored", "flipped", "upright", "upside_down") if pose.mirrored \
            else ("upright", "upside_down", "mirrored", "flipped")
        plain = min((header, alt_turned), key=lambda n: scores[n])
        turned = min((header_turned, alt), key=lambda n: scores[n])
        if scores[turned] * ratio <= scores[plain]:
            other = plain
            pick = alt if scores[alt] * ratio <= scores[header_turned] else header_turned
        else:
            other = turned
            pick = alt_turned if scores[alt_turned] * ratio <= scores[header] else header
        choice[pose.id] = pick
        ratios[pose.id] = scores[other] / scores[pick] if math.isfinite(scores[other]) \
            else math.inf
    return OrientationChoice(choice, rms, ratios)


def with_rolls(cal: Calibration, rolls: Mapping[str, float]) -> Calibration:
    """The calibration with each sensor's roll (found beforehand, e.g. by the rig learner)
    recorded, so that applying it to the header's rig rolls the pose too."""
    sensors = {sid: replace(c, roll_deg=rolls.get(sid, 0.0)) for sid, c in cal.sensors.items()}
    return replace(cal, sensors=sensors)


def check_plausible(report: CalibrationReport, rig: Rig, loso_mm: float | None = None,
                    limits: Limits | None = None) -> list[str]:
    """Why this fit must not be used, one sentence per reason (empty: plausible)."""
    lim = limits or Limits()
    cal = report.calibration
    out = []
    if cal.baseline_mm is not None and rig.baseline_mm > 0 and \
            abs(cal.baseline_mm - rig.baseline_mm) > lim.baseline_share * rig.baseline_mm:
        out.append(f"the fitted baseline {cal.baseline_mm:.0f} mm is "
                   f"{abs(cal.baseline_mm / rig.baseline_mm - 1):.0%} from the header's "
                   f"{rig.baseline_mm:.0f} mm (limit {lim.baseline_share:.0%}): measure it and "
                   "fix the sensors' x_mm, or calibrate with --no-baseline")
    if cal.target_radius_mm is not None:
        lo, hi = lim.radius_range
        r0 = rig.target_radius_mm
        if not lo * r0 <= cal.target_radius_mm <= hi * r0:
            out.append(f"the fitted target radius {cal.target_radius_mm:.0f} mm is outside "
                       f"{lo:g}-{hi:g} times the header's {r0:.0f} mm: check target_radius_mm, "
                       "or calibrate with --no-radius")
    for sid, c in cal.sensors.items():
        if abs(c.yaw_deg) > lim.max_yaw_deg:
            out.append(f"sensor {sid}'s yaw would change by {c.yaw_deg:+.1f} deg (limit "
                       f"{lim.max_yaw_deg:g}): check its yaw_deg")
        if not lim.scale_range[0] <= c.scale <= lim.scale_range[1]:
            out.append(f"sensor {sid}'s range scale {c.scale:.3f} is outside "
                       f"{lim.scale_range[0]:g}-{lim.scale_range[1]:g}")
        if abs(c.offset_mm) > lim.max_offset_mm:
            out.append(f"sensor {sid}'s range offset {c.offset_mm:+.0f} mm is beyond "
                       f"{lim.max_offset_mm:g} mm")
    if math.isfinite(report.noise_mm) and report.rms_after_mm > \
            lim.max_noise_ratio * max(report.noise_mm, 1.0):
        out.append(f"the residuals after the fit ({report.rms_after_mm:.1f} mm RMS) are "
                   f"{report.rms_after_mm / max(report.noise_mm, 1.0):.1f} times the readings' "
                   f"noise ({report.noise_mm:.1f} mm; limit {lim.max_noise_ratio:g}): the model "
                   "does not describe this rig (orientation, labels or spots wrong?)")
    if loso_mm is not None and loso_mm > lim.max_loso_mm:
        out.append(f"a spot left out of the fit comes out {loso_mm:.0f} mm off (RMS over the "
                   f"spots, limit {lim.max_loso_mm:g} mm): the fit does not carry over to "
                   "spots it has not seen")
    return out


def leave_one_spot_out(rig: Rig, samples: Sequence[Sample],
                       frames_by_spot: Mapping[tuple[float, float],
                                               Sequence[Mapping[str, ZoneFrame | None]]],
                       fit: Callable[[Sequence[Sample]], Calibration],
                       estimate: Callable[[Calibration, Sequence[Mapping[str, ZoneFrame | None]]],
                                          list[tuple[float, float] | None]]
                       ) -> dict[tuple[float, float], float]:
    """Per spot, the mean position error of the calibration fitted without it.

    ``fit`` makes a calibration from samples; ``estimate`` runs the estimator with a
    calibration over frame pairs and returns their positions (None: no position). Spots
    whose fit fails (too few spots left for a sensor) are left out of the result.
    """
    out: dict[tuple[float, float], float] = {}
    for spot, pairs in frames_by_spot.items():
        rest = [s for s in samples if s.truth_xy_mm != spot]
        try:
            cal = fit(rest)
        except ValueError:
            continue
        positions = [p for p in estimate(cal, pairs) if p is not None]
        if positions:
            out[spot] = float(np.mean([math.hypot(x - spot[0], y - spot[1])
                                       for x, y in positions]))
    return out
