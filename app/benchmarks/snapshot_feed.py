"""Synthetic snapshots, shaped as the acquisition publishes them, for MQTT benchmarks and tests.

The publisher only reads a snapshot's result, health, pause flag and estimator, so these
carry no frames; the target follows a path the caller chooses.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable

from app.service.hub import Hub
from app.service.snapshot import SensorHealth, SensorState, Snapshot
from tracking.geometry import Rig
from tracking.result import TrackResult

Path = Callable[[float], tuple[float, float] | None]


def circle(t_s: float, phase: float = 0.0) -> tuple[float, float]:
    """A target walking a 300 mm circle in 6.3 s (at most 20 mm per frame at 15 Hz)."""
    return (470.0 + 300.0 * math.cos(t_s + phase), 500.0 + 300.0 * math.sin(t_s + phase))


class SnapshotMaker:
    """Numbered snapshots of one rig with both sensors delivering."""

    def __init__(self, rig: Rig, sensor_ids: tuple[str, ...] = ("left", "right")) -> None:
        self.rig = rig
        self.sensor_ids = sensor_ids
        self.seq = 0

    def make(self, t_s: float, xy_mm: tuple[float, float] | None, *,
             sensor_state: SensorState = "ok", paused: bool = False,
             estimator: str = "best") -> Snapshot:
        self.seq += 1
        if xy_mm is None:
            result = TrackResult.no_target(t_s, estimator)
        else:
            result = TrackResult(t_s=t_s, estimator=estimator, valid=True, x_mm=xy_mm[0],
                                 y_mm=xy_mm[1], sigma_mm=5.0, quality=0.9)
        health = {sid: SensorHealth(sensor_id=sid, state=sensor_state, frames=self.seq,
                                    last_frame_age_s=0.01)
                  for sid in self.sensor_ids}
        return Snapshot(seq=self.seq, t_s=t_s, wall_time=time.time(), mode="sim", rig=self.rig,
                        frames=dict.fromkeys(self.sensor_ids), health=health, result=result,
                        paused=paused, meta={"estimator": estimator})


async def feed(hub: Hub, maker: SnapshotMaker, seconds: float, hz: float = 15.0,
               path: Path = circle) -> int:
    """Publish snapshots into ``hub`` at ``hz`` for ``seconds``; returns how many."""
    loop = asyncio.get_running_loop()
    start = loop.time()
    n = 0
    while (now := loop.time()) - start < seconds:
        hub.publish(maker.make(now, path(now - start)))
        n += 1
        await asyncio.sleep(max(0.0, start + n / hz - loop.time()))
    return n
