"""Rig calibration: per-sensor range offset and scale, yaw, baseline, effective radius.

The paper blames its remaining y-shift on missing calibration. With the target placed at
known spots (truth lines of a recording), the zone distances that see the target are
predicted by the ``best`` forward model for a candidate rig, and the rig's parameters are
fitted by robust least squares (scipy's ``least_squares`` with a soft-L1 loss). The result
corrects a rig (:meth:`apply`) and each frame's distances (:meth:`correct_frame`:
``d' = scale * d + offset``).

No I/O here: ``to_dict``/``from_dict`` give plain data that ``app`` writes as TOML.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracking.frames import TargetStatus, ZoneFrame
from tracking.geometry import DISTANCE_MODELS, DistanceModel, Rig
from tracking.model import ZoneModel, below_horizon, zone_returns

FloatArray = NDArray[np.float64]

FORMAT_VERSION = 1


@dataclass(frozen=True)
class SensorCorrection:
    """Correction of one sensor: ``d' = scale * d + offset_mm``; yaw added to the pose."""

    offset_mm: float = 0.0
    scale: float = 1.0
    yaw_deg: float = 0.0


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
            new = replace(pose, yaw_deg=pose.yaw_deg + corr.yaw_deg)
            if i == 1 and self.baseline_mm is not None and first is not None:
                dx, dy = pose.x_mm - first.x_mm, pose.y_mm - first.y_mm
                length = math.hypot(dx, dy) or 1.0
                k = self.baseline_mm / length
                new = replace(new, x_mm=first.x_mm + dx * k, y_mm=first.y_mm + dy * k)
            poses.append(new)
        return Rig(sensors=tuple(poses), resolution=rig.resolution,
                   target_radius_mm=self.target_radius_mm or rig.target_radius_mm,
                   distance_model=self.distance_model or rig.distance_model)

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
        out: dict[str, Any] = {"version": FORMAT_VERSION, "sensors": {
            sid: {"offset_mm": round(c.offset_mm, 3), "scale": round(c.scale, 6),
                  "yaw_deg": round(c.yaw_deg, 4)} for sid, c in self.sensors.items()}}
        if self.baseline_mm is not None:
            out["baseline_mm"] = round(self.baseline_mm, 3)
        if self.target_radius_mm is not None:
            out["target_radius_mm"] = round(self.target_radius_mm, 3)
        if self.distance_model is not None:
            out["distance_model"] = self.distance_model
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
                    float(entry.get("yaw_deg", 0.0)))
            except (TypeError, ValueError, AttributeError):
                raise ValueError(f"calibration sensors.{sid}: offset_mm, scale and yaw_deg "
                                 "must be numbers") from None
            if not 0.5 <= sensors[str(sid)].scale <= 2.0:
                raise ValueError(f"calibration sensors.{sid}.scale must be 0.5-2.0")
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
        return cls(sensors, num("baseline_mm"), num("target_radius_mm"), model)


@dataclass(frozen=True)
class Sample:
    """Zones of one frame that saw the target, with the known target position."""

    sensor_id: str
    zones: NDArray[np.intp]
    distance_mm: FloatArray
    truth_xy_mm: tuple[float, float]


@dataclass(frozen=True)
class CalibrationReport:
    """The fit and its residuals (mm) before and after, per distance model."""

    calibration: Calibration
    rms_before_mm: float
    rms_after_mm: float
    n_zones: int
    rms_by_model_mm: Mapping[str, float]
    best_model: DistanceModel


_PARAMS_PER_SENSOR = 3  # offset, scale, yaw


def _unpack(theta: FloatArray, ids: Sequence[str], fit_baseline: bool, fit_radius: bool,
            base: Rig) -> tuple[Calibration, Rig]:
    sensors = {}
    for i, sid in enumerate(ids):
        off, log_scale, yaw = theta[i * 3:(i + 1) * 3]
        sensors[sid] = SensorCorrection(float(off), float(math.exp(log_scale)), float(yaw))
    k = len(ids) * _PARAMS_PER_SENSOR
    baseline = float(theta[k]) if fit_baseline else None
    radius = float(theta[k + int(fit_baseline)]) if fit_radius else None
    cal = Calibration(sensors, baseline, radius, base.distance_model)
    return cal, cal.apply(base)


def _residuals(theta: FloatArray, samples: Sequence[Sample], ids: Sequence[str],
               base: Rig, fit_baseline: bool, fit_radius: bool, per_axis: int | None) -> FloatArray:
    cal, rig = _unpack(theta, ids, fit_baseline, fit_radius, base)
    models = {p.id: ZoneModel.build(p, rig.resolution, per_axis) for p in rig.sensors}
    out = []
    for s in samples:
        corr = cal.sensors[s.sensor_id]
        obs = s.distance_mm * corr.scale + corr.offset_mm
        pred, _sig, miss, _d = zone_returns(models[s.sensor_id].subset(s.zones),
                                            np.array([s.truth_xy_mm]), rig.target_radius_mm,
                                            rig.distance_model)
        value = np.where(np.isnan(pred[0]), obs + miss[0] + 30.0, pred[0])
        out.append(obs - value)
    return np.concatenate(out) if out else np.zeros(0)


def fit_calibration(rig: Rig, samples: Sequence[Sample], *, fit_baseline: bool = True,
                    fit_radius: bool = True,
                    per_axis: int | None = None) -> CalibrationReport:
    """Least-squares calibration from target zones at known spots, for both distance models.

    Needs at least two spots seen by each sensor (offset, scale and yaw per sensor would
    otherwise trade off against each other).
    """
    ids = [p.id for p in rig.sensors]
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
    for model in DISTANCE_MODELS:
        base = replace(rig, distance_model=model)
        theta0 = np.zeros(len(ids) * _PARAMS_PER_SENSOR + int(fit_baseline) + int(fit_radius))
        if fit_baseline:
            theta0[len(ids) * 3] = rig.baseline_mm
        if fit_radius:
            theta0[-1] = rig.target_radius_mm
        args = (samples, ids, base, fit_baseline, fit_radius, per_axis)
        before = _residuals(theta0, *args)
        theta = _solve(theta0, args)
        after = _residuals(theta, *args)
        cal, _ = _unpack(theta, ids, fit_baseline, fit_radius, base)
        reports[model] = (cal, _rms(before), _rms(after))
    best: DistanceModel = min(DISTANCE_MODELS, key=lambda m: reports[m][2])
    cal, _, rms_after = reports[best]
    before_configured = reports[rig.distance_model][1]
    n = sum(int(s.zones.size) for s in samples)
    return CalibrationReport(cal, before_configured, rms_after, n,
                             {m: reports[m][2] for m in DISTANCE_MODELS}, best)


def _rms(r: FloatArray) -> float:
    return float(np.sqrt(np.mean(r**2))) if r.size else float("nan")


def _solve(theta0: FloatArray, args: tuple[Any, ...]) -> FloatArray:
    def fun(theta: FloatArray) -> FloatArray:
        return _residuals(theta, *args)

    from scipy.optimize import least_squares

    # A robust loss: a few zones that caught the floor or a board must not pull the fit.
    sol = least_squares(fun, theta0, loss="soft_l1", f_scale=10.0, diff_step=1e-4,
                        x_scale="jac", max_nfev=200)
    return np.asarray(sol.x)


def samples_from_frames(rig: Rig, frames: Sequence[ZoneFrame],
                        truth: Sequence[tuple[float, float] | None],
                        background: Any = None) -> list[Sample]:
    """Pick, per frame, the zones that saw the target cleanly; ``truth[i]`` is frame i's spot.

    Kept: status 5 or 6, not background, looking above the horizon (below it the floor's
    returns merge into the target's pulse), and near the range of a target at the known spot
    (chosen without the rig's yaw, which calibration may have to correct).
    """
    out = []
    for frame, spot in zip(frames, truth, strict=True):
        if spot is None or frame.sensor_id not in {p.id for p in rig.sensors}:
            continue
        pose = rig.sensor(frame.sensor_id)
        ok = np.isin(frame.target_status, [int(TargetStatus.VALID),
                                           int(TargetStatus.VALID_NO_WRAP_CHECK)])
        ok &= (frame.nb_target_detected > 0) & ~below_horizon(pose, rig.resolution)
        if background is not None and background.is_learned(frame.sensor_id):
            ok &= ~background.background_mask(frame)
        # Near the range a target at the spot would have (whatever the yaw): the surface is
        # |spot - sensor| - R away, and an axial distance is at most that.
        expected = float(np.hypot(spot[0] - pose.x_mm, spot[1] - pose.y_mm)) \
            - rig.target_radius_mm
        with np.errstate(invalid="ignore"):
            near = np.abs(frame.distance_mm - expected * 0.97) < 0.1 * expected + 40.0
        idx = np.flatnonzero(ok & near)
        if idx.size:
            out.append(Sample(frame.sensor_id, idx, frame.distance_mm[idx], spot))
    return out


