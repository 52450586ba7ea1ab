"""Snapshot -> plain JSON data (REST and WebSocket share these shapes), encoded with orjson.

Grids go out as integer millimetres in chip order (zone k = element k); the dashboard maps
them to screen cells with the mirroring documented in ``tracking/geometry.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson

from app import __version__
from app.service.snapshot import SensorHealth, Snapshot
from drivers.sim.scene import BOARD_LENGTH_MM, BRACKET_DEPTH_MM
from tracking.frames import ZoneFrame
from tracking.geometry import Rig, grid_size, zone_angles_deg
from tracking.result import ZONE_REASONS, TrackResult
from tracking.zones import ZoneEvent, ZoneState

if TYPE_CHECKING:
    from app.zones.config import ZoneConfig
    from app.zones.runtime import ZoneUpdate


def dumps(data: Any) -> bytes:
    return orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY)


def _num(value: float | None, digits: int = 1) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), digits)


def position(snap: Snapshot) -> dict[str, Any]:
    """``GET /api/position``: contracts.md's shape plus optional extras."""
    r = snap.result
    return {
        "t": round(snap.wall_time, 3),
        "seq": snap.seq,
        "valid": bool(r.valid),
        "x_mm": _num(r.x_mm) if r.valid else None,
        "y_mm": _num(r.y_mm) if r.valid else None,
        "sigma_mm": _num(r.sigma_mm) if r.valid else None,
        "estimator": r.estimator,
        "sensors": {sid: h.state for sid, h in snap.health.items()},
        "degraded": bool(r.degraded),
        "flags": list(r.flags),
        "quality": _num(r.quality, 3) or 0.0,
        "vx_mm_s": _num(r.vx_mm_s),
        "vy_mm_s": _num(r.vy_mm_s),
        "mode": snap.mode,
        "paused": snap.paused,
    }


def learned_rig(pipeline: Any) -> dict[str, Any] | None:
    """``/api/health``'s ``rig``: what ``best``'s rig learner found about the rig, in
    numbers and in words (tracking/rig_learning.py); None while another estimator runs."""
    learned = getattr(pipeline, "learned_rig", None)
    if learned is None or getattr(pipeline, "estimator", "best") != "best":
        return None
    out: dict[str, Any] = learned.to_dict(pipeline.rig)
    return out


def sensor_health(h: SensorHealth) -> dict[str, Any]:
    return {
        "state": h.state,
        "frames": h.frames,
        "frames_missed": h.frames_missed,
        "errors": h.errors,
        "reinits": h.reinits,
        "last_frame_age_s": _num(h.last_frame_age_s, 3),
        "last_error": h.last_error,
        "retry_in_s": _num(h.retry_in_s, 2),
        "bytes_per_frame": h.bytes_per_frame,
        "frames_duplicate": h.frames_duplicate,
        "frames_corrupt": h.frames_corrupt,
        "bus_retries": h.bus_retries,
        "warning": h.warning,
    }


def _ints(arr: Any) -> list[int]:
    return [int(v) for v in np.rint(np.nan_to_num(np.asarray(arr, dtype=np.float64)))]


def grid(frame: ZoneFrame | None, result: TrackResult, sensor_id: str,
         resolution: int, now_s: float) -> dict[str, Any]:
    """One sensor's latest grid plus the explanation of each zone."""
    expl = result.zones.get(sensor_id)
    reasons = list(expl.reasons) if expl is not None else (
        ["missing"] * resolution if frame is None else [])
    out: dict[str, Any] = {
        "sensor": sensor_id,
        "resolution": resolution if frame is None else frame.resolution,
        "seq": None if frame is None else frame.seq,
        "age_s": None if frame is None else _num(max(0.0, now_s - frame.t_s), 3),
        "reasons": reasons,
        "used": [k for k, reason in enumerate(reasons) if reason == "used"],
    }
    if frame is None:
        out.update(distance_mm=None, target_status=None, nb_target_detected=None)
        return out
    out["distance_mm"] = _ints(frame.distance_mm)
    out["target_status"] = [int(v) for v in frame.target_status]
    out["nb_target_detected"] = [int(v) for v in frame.nb_target_detected]
    if frame.range_sigma_mm is not None:
        out["range_sigma_mm"] = _ints(frame.range_sigma_mm)
    if frame.ambient_per_spad is not None:
        out["ambient_per_spad"] = [round(float(v), 1) for v in frame.ambient_per_spad]
    if frame.signal_per_spad is not None:
        out["signal_per_spad"] = [round(float(v), 1) for v in frame.signal_per_spad]
    return out


def frames(snap: Snapshot) -> dict[str, Any]:
    """``GET /api/frames/latest`` and the body of each WebSocket ``frame`` message."""
    return {
        "seq": snap.seq,
        "t": round(snap.wall_time, 3),
        "sensors": {sid: grid(f, snap.result, sid, snap.rig.resolution, snap.t_s)
                    for sid, f in snap.frames.items()},
        "reason_codes": list(ZONE_REASONS),
    }


def health_summary(snap: Snapshot) -> dict[str, Any]:
    return {sid: {"state": h.state, "frames": h.frames, "errors": h.errors,
                  "last_frame_age_s": _num(h.last_frame_age_s, 3),
                  "last_error": h.last_error, "retry_in_s": _num(h.retry_in_s, 2),
                  "warning": h.warning}
            for sid, h in snap.health.items()}


def zone_full(state: ZoneState, config: ZoneConfig) -> dict[str, Any]:
    """A zone with its live state (``GET /api/zones``); ``config`` is its ZoneConfig."""
    return {
        "id": state.zone_id, "name": config.label, "kind": state.kind,
        "points_mm": [[x, y] for x, y in config.points_mm], "margin_mm": config.margin_mm,
        "hold_s": config.hold_s, "occupied": state.occupied, "state": state.state,
        "tracks": list(state.tracks), "held": list(state.held), "waiting": list(state.waiting),
        "suppressed": list(state.suppressed),
        "since": _num(state.since_t_s, 3) if state.since_t_s is not None else None,
        "reason": state.reason,
    }


def zone_messages(update: ZoneUpdate, config_of: Callable[[str], ZoneConfig | None]
                  ) -> list[tuple[str, str]]:
    """(zone id, encoded ``zone`` message) for one zone update, per zone that changed.

    contracts.md's keys (``id``, ``occupied``, ``t``, ``reason``) plus the state, the zone's
    name and kind, its tracks and the event (``entered`` ... ``cleared``, or null when only
    the state changed, e.g. a track lost inside and held).
    """
    last_event: dict[str, ZoneEvent] = {e.zone_id: e for e in update.events}  # the last wins
    out = []
    for state in update.changed:
        config = config_of(state.zone_id)
        event = last_event.get(state.zone_id)
        out.append((state.zone_id, dumps({
            "type": "zone", "id": state.zone_id, "occupied": state.occupied,
            "t": round(update.t_s, 3), "reason": state.reason, "state": state.state,
            "name": config.label if config is not None else state.zone_id,
            "kind": state.kind, "tracks": list(state.tracks), "held": list(state.held),
            "event": None if event is None else event.kind,
            "track": None if event is None else event.track,
            "cause": None if event is None else event.cause}).decode()))
    for zone_id in update.removed:
        event = last_event.get(zone_id)
        out.append((zone_id, dumps({"type": "zone", "id": zone_id, "occupied": False,
                                    "t": round(update.t_s, 3),
                                    "reason": "the zone was removed", "state": "empty",
                                    "removed": True,
                                    "event": None if event is None else event.kind}).decode()))
    return out


def zone_brief(state: ZoneState) -> dict[str, Any]:
    """A zone's state as ``frame`` messages carry it (``/api/zones`` has the rest)."""
    return {"id": state.zone_id, "state": state.state, "occupied": state.occupied,
            "tracks": list(state.tracks), "held": list(state.held)}


def frame_message(snap: Snapshot) -> dict[str, Any]:
    """One WebSocket ``frame`` message: grids, reasons, position, health, zones, seq, time."""
    body = frames(snap)
    body.update(type="frame", position=position(snap), health=health_summary(snap),
                trail_mm=[[round(x), round(y)] for x, y in snap.trail_mm],
                zones=[zone_brief(z) for z in snap.zones],
                server_time=round(snap.wall_time, 4))
    return body


def frame_layout(rig: Rig) -> dict[str, float]:
    """The paper's 1 m frame (the simulator's boards) centred on the first two sensors,
    the back board's inner face just behind them."""
    xs = [s.x_mm for s in rig.sensors[:2]] or [470.0]
    ys = [s.y_mm for s in rig.sensors[:2]] or [0.0]
    centre_x = (min(xs) + max(xs)) / 2.0 if len(xs) > 1 else xs[0] + 470.0
    return {"x0_mm": centre_x - BOARD_LENGTH_MM / 2.0, "y0_mm": min(ys) - BRACKET_DEPTH_MM,
            "side_mm": BOARD_LENGTH_MM}


def rig_info(rig: Rig) -> dict[str, Any]:
    """Sensor poses and zone geometry for a client to draw the rig without guessing."""
    az, el = zone_angles_deg(rig.resolution)
    return {
        "frame": frame_layout(rig),
        "resolution": rig.resolution,
        "grid": grid_size(rig.resolution),
        "target_radius_mm": rig.target_radius_mm,
        "distance_model": rig.distance_model,
        "baseline_mm": round(rig.baseline_mm, 1),
        "fov_deg": 60.0,
        "zone_azimuth_deg": [round(float(v), 3) for v in az],
        "zone_elevation_deg": [round(float(v), 3) for v in el],
        "sensors": [{"id": s.id, "x_mm": s.x_mm, "y_mm": s.y_mm, "z_mm": s.z_mm,
                     "yaw_deg": s.yaw_deg, "pitch_deg": s.pitch_deg, "roll_deg": s.roll_deg,
                     "mirrored": s.mirrored}
                    for s in rig.sensors],
    }


def hello_message(rig: Rig, mode: str, viser_port: int | None,
                  frame_bytes: dict[str, int | None], ranging_hz: int,
                  estimator: str, frame_size_mm: float = 1000.0) -> dict[str, Any]:
    return {
        "type": "hello",
        "version": __version__,
        "mode": mode,
        "rig": rig_info(rig),
        "frame_size_mm": frame_size_mm,
        "bytes_per_frame": frame_bytes,
        "ranging_hz": ranging_hz,
        "estimator": estimator,
        "viser_port": viser_port,
    }


class MessageCache:
    """Encode each snapshot's ``frame`` message once, however many clients send it.

    Also keeps, per snapshot, the read time of its newest sensor frame, which every
    client's send needs for the latency metric (computed once, not once per client).
    """

    def __init__(self) -> None:
        self._text = ""
        self._newest_s: float | None = None
        self._obj: Snapshot | None = None

    def _refresh(self, snap: Snapshot) -> None:
        if snap is not self._obj:
            self._text = dumps(frame_message(snap)).decode()
            self._newest_s = max((f.t_s for f in snap.frames.values() if f is not None),
                                 default=None)
            self._obj = snap

    def frame_text(self, snap: Snapshot) -> str:
        self._refresh(snap)
        return self._text

    def frame(self, snap: Snapshot) -> tuple[str, float | None]:
        """The encoded message and its newest frame's read time (None: no frame)."""
        self._refresh(snap)
        return self._text, self._newest_s
