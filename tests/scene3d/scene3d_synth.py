"""Synthetic snapshots for the 3D scene tests, built from real ZoneFrame / TrackResult.

``scene_snapshot`` takes its frames from the simulator (``drivers/sim/scene.py``) for pictures
and coalescing tests; the handle tests use hand-picked distances instead.
"""

from __future__ import annotations

import time

import numpy as np

from app.service.snapshot import SensorHealth, Snapshot
from drivers.sim.scene import Scene
from tracking.frames import TargetStatus, ZoneFrame
from tracking.geometry import Rig, zone_points_mm
from tracking.result import TrackResult, ZoneExplanation

VALID = int(TargetStatus.VALID)
NO_TARGET = int(TargetStatus.NO_TARGET)


def frame(sensor_id: str, distance_mm: list[float] | np.ndarray, status: list[int] | np.ndarray,
          seq: int = 1) -> ZoneFrame:
    """A ZoneFrame with one target per zone where the status is valid."""
    status_arr = np.asarray(status, dtype=np.uint8)
    nb = (status_arr != NO_TARGET).astype(np.uint8)
    return ZoneFrame(sensor_id, 0.0, seq, np.asarray(distance_mm, dtype=np.float64),
                     status_arr, nb)


def snapshot(rig: Rig, frames: dict[str, ZoneFrame | None], result: TrackResult, *,
             seq: int = 1, trail_mm: tuple[tuple[float, float], ...] = (),
             paused: bool = False, states: dict[str, str] | None = None) -> Snapshot:
    """A Snapshot as the acquisition loop would publish it."""
    states = states or {}
    health = {s.id: SensorHealth(s.id, states.get(s.id, "ok"), frames=seq)  # type: ignore[arg-type]
              for s in rig.sensors}
    return Snapshot(seq=seq, t_s=float(seq), wall_time=time.time(), mode="sim", rig=rig,
                    frames=frames, health=health, result=result, trail_mm=trail_mm,
                    paused=paused)


def scene_snapshot(rig: Rig, target_xy_mm: tuple[float, float] | None, *, seq: int = 1,
                   sigma_mm: float = 25.0, estimator: str = "best",
                   trail_mm: tuple[tuple[float, float], ...] = ()) -> Snapshot:
    """The simulator's frames for a target (noise off) with the estimate exactly at the
    target; zones whose hit point lies on the target's surface are marked used."""
    sim = Scene.paper_rig(target_xy_mm=target_xy_mm, baseline_mm=rig.baseline_mm,
                          noise=False, failures=False, target_radius_mm=rig.target_radius_mm)
    frames: dict[str, ZoneFrame | None] = {}
    zones: dict[str, ZoneExplanation] = {}
    for pose in rig.sensors:
        f = sim.measure(pose.id, rig.resolution, float(seq), seq=seq)
        frames[pose.id] = f
        valid = f.valid_mask()
        on_target = np.zeros(rig.resolution, dtype=bool)
        if target_xy_mm is not None:
            hits = zone_points_mm(pose, rig.resolution, f.distance_mm, rig.distance_model)
            off_axis = np.hypot(hits[:, 0] - target_xy_mm[0], hits[:, 1] - target_xy_mm[1])
            on_target = valid & (off_axis < rig.target_radius_mm + 40.0)
        reasons = tuple("used" if h else ("background" if v else "status")
                        for h, v in zip(on_target, valid, strict=True))
        zones[pose.id] = ZoneExplanation(pose.id, reasons)
    if target_xy_mm is None:
        result = TrackResult.no_target(float(seq), estimator, zones)
    else:
        result = TrackResult(t_s=float(seq), estimator=estimator, valid=True,
                             x_mm=target_xy_mm[0], y_mm=target_xy_mm[1], sigma_mm=sigma_mm,
                             zones=zones, quality=0.9)
    return snapshot(rig, frames, result, seq=seq, trail_mm=trail_mm)
