"""Snapshots -> the state messages worth sending, at a rate a home automation can store.

The acquisition publishes a snapshot per frame pair (15-60 a second). Home Assistant's
recorder writes a row for every state change, so the position goes out at most
``position_hz`` times a second and, for a target that stands still, only after it moved
``position_min_change_mm`` (or every ``position_heartbeat_s``). Presence, zones and sensor
states go out when they change.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import orjson

from app.integrations.discovery import OFF, ON
from app.service.snapshot import SensorHealth, Snapshot
from app.web import serialize

FIRST_RATE_S = 3.0
"""A sensor's first frame rate goes out this long after its first report."""
MIN_RATE_WINDOW_S = 0.5
"""Shorter windows give no frame rate (null: Home Assistant shows unknown)."""
POSITION_FIELDS = ("t", "valid", "x_mm", "y_mm", "sigma_mm", "estimator", "degraded", "paused")
"""contracts.md's position payload, plus ``degraded`` and ``paused``."""


def dumps(data: Any) -> bytes:
    return orjson.dumps(data)


def on_off(value: bool) -> bytes:
    return (ON if value else OFF).encode()


def position_payload(snap: Snapshot) -> dict[str, Any]:
    """The position as ``GET /api/position`` rounds it, limited to the MQTT fields."""
    full = serialize.position(snap)
    return {k: full[k] for k in POSITION_FIELDS}


@dataclass
class PositionGate:
    """Decides which positions go out: rate-limited, on change, with a heartbeat."""

    hz: float
    min_change_mm: float
    heartbeat_s: float
    _sent_at_s: float | None = None
    _sent: tuple[bool, float | None, float | None, str] | None = None

    def open(self, now_s: float) -> bool:
        """False while the rate limit forbids any position (skips building the payload)."""
        return self._sent_at_s is None or now_s - self._sent_at_s >= 1.0 / self.hz - 1e-6

    def due(self, now_s: float, payload: Mapping[str, Any]) -> bool:
        """True when ``payload`` should be published now (and then remembers it as sent)."""
        if not self.open(now_s):
            return False
        key = (bool(payload["valid"]), payload["x_mm"], payload["y_mm"],
               str(payload["estimator"]))
        quiet = self._sent_at_s is not None and now_s - self._sent_at_s < self.heartbeat_s
        if quiet and not self._changed(key):
            return False
        self._sent, self._sent_at_s = key, now_s
        return True

    def _changed(self, key: tuple[bool, float | None, float | None, str]) -> bool:
        if self._sent is None:
            return True
        valid, x, y, estimator = key
        old_valid, ox, oy, old_estimator = self._sent
        if valid != old_valid or estimator != old_estimator:
            return True
        if not valid or x is None or y is None or ox is None or oy is None:
            return False
        return math.hypot(x - ox, y - oy) >= max(self.min_change_mm, 1e-9)


@dataclass
class PresenceDebounce:
    """ON at once when a target is tracked; OFF only after ``off_delay_s`` without one."""

    off_delay_s: float
    state: bool | None = None
    _last_seen_s: float | None = None

    def update(self, now_s: float, present: bool) -> bool | None:
        """The new state when it changed (or on the first call), else None."""
        if present:
            self._last_seen_s = now_s
            new = True
        elif self._last_seen_s is None:
            new = False
        else:
            new = now_s - self._last_seen_s < self.off_delay_s
        if new == self.state:
            return None
        self.state = new
        return new


@dataclass
class _SensorSent:
    state: str
    errors: int
    frames: int
    at_s: float
    rate_known: bool


@dataclass
class SensorReporter:
    """Per-sensor diagnostics: on a change of state or error count, else every interval.

    The frame rate is frames delivered over the time since the previous report (a mean
    over the interval, not a noisy instant value); the first report cannot know it, so a
    second one follows after :data:`FIRST_RATE_S`.
    """

    interval_s: float
    _sent: dict[str, _SensorSent] = field(default_factory=dict)

    def report(self, now_s: float, health: SensorHealth) -> dict[str, Any] | None:
        """The diagnostics payload when one is due, else None."""
        last = self._sent.get(health.sensor_id)
        if last is not None and last.state == health.state and last.errors == health.errors:
            wait_s = self.interval_s if last.rate_known else min(FIRST_RATE_S, self.interval_s)
            if now_s - last.at_s < wait_s:
                return None
        rate: float | None = None
        if health.state != "ok":
            rate = 0.0
        elif last is not None and now_s - last.at_s >= MIN_RATE_WINDOW_S:
            rate = max(0, health.frames - last.frames) / (now_s - last.at_s)
        self._sent[health.sensor_id] = _SensorSent(health.state, health.errors, health.frames,
                                                   now_s, rate is not None)
        age = health.last_frame_age_s
        return {
            "state": health.state,
            "frame_rate_hz": None if rate is None else round(rate, 1),
            "frames": health.frames,
            "frames_missed": health.frames_missed,
            "errors": health.errors,
            "reinits": health.reinits,
            "last_error": health.last_error,
            "last_frame_age_s": None if age is None else round(age, 2),
        }
