"""The immutable snapshot the acquisition loop publishes after each frame pair.

REST, WebSocket and the 3D scene read snapshots only; none of them touches the bus.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from tracking.frames import ZoneFrame
from tracking.geometry import Rig
from tracking.result import TrackResult
from tracking.zones import ZoneState

Mode = Literal["real", "sim", "replay"]
SensorState = Literal["starting", "ok", "retrying", "failed", "paused"]


@dataclass(frozen=True)
class SensorHealth:
    """One sensor's state as health and the dashboard report it."""

    sensor_id: str
    state: SensorState
    frames: int = 0
    frames_missed: int = 0
    errors: int = 0
    reinits: int = 0
    last_frame_age_s: float | None = None
    last_error: str | None = None
    retry_in_s: float | None = None
    bytes_per_frame: int | None = None
    frames_duplicate: int = 0
    """Frames the chip still held from the previous read (dropped by the driver)."""
    frames_corrupt: int = 0
    """Frames that failed the driver's checks (dropped without a re-init)."""
    bus_retries: int = 0
    """Reads and firmware chunks the driver repeated after a NACK or bus timeout."""
    warning: str | None = None
    """A standing problem that does not stop the sensor (e.g. the L5CX image on an L7CX)."""


@dataclass(frozen=True, eq=False)
class Snapshot:
    """Everything a view needs to draw one moment.

    ``seq`` increases by one per published snapshot; ``t_s`` is the service's monotonic
    clock at publication, ``wall_time`` the Unix time, for latency figures.
    """

    seq: int
    t_s: float
    wall_time: float
    mode: Mode
    rig: Rig
    frames: dict[str, ZoneFrame | None]
    health: dict[str, SensorHealth]
    result: TrackResult
    trail_mm: tuple[tuple[float, float], ...] = ()
    paused: bool = False
    meta: dict[str, str] = field(default_factory=dict)
    zones: tuple[ZoneState, ...] = ()
    """Every zone's state after this moment's position (``app.zones.runtime``)."""
