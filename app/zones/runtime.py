"""The zones at run time: each published position goes through the track linker and the
zone engine, and every listener (WebSocket, history, MQTT) hears what changed.

:meth:`ZoneRuntime.evaluate` runs on the event loop once per snapshot, before the snapshot
is built (so ``frame`` messages carry the zone states of the same moment). It costs tens of
microseconds (``tof-tracker bench --only zones``) and listeners must be as cheap: they hand
work to queues, never wait.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from app.zones.config import ZoneConfig
from tracking.result import TrackResult
from tracking.zones import Observation, TrackLinker, ZoneEngine, ZoneEvent, ZoneState

log = logging.getLogger(__name__)

Position = tuple[float, float, float | None]
_NOT_SEEN = frozenset({"coasting", "gated"})


@dataclass(frozen=True)
class ZoneUpdate:
    """One evaluation: its events, every zone's state, the zones whose state changed, and
    the positions no exclusion zone hides (what history stores)."""

    t_s: float
    events: tuple[ZoneEvent, ...]
    states: tuple[ZoneState, ...]
    changed: tuple[ZoneState, ...]
    visible: tuple[Observation, ...]
    removed: tuple[str, ...] = ()
    """Ids of zones that no longer exist (after :meth:`ZoneRuntime.replace`)."""


Listener = Callable[[ZoneUpdate], None]


def positions_from_result(result: TrackResult) -> list[Position]:
    """The tracker's positions now, as (x_mm, y_mm, sigma_mm).

    The one place that reads the tracker's output: today's tracker reports at most one
    target; a multi-target tracker adds its positions here (the linker gives them ids).
    A coasting track (the tracker's prediction, no measurement this frame) is not a
    sighting: zones hold rather than follow a guess that drifts away as its sigma grows.
    Nor is a ``gated`` result (the raw estimate the tracker refused as a jump or an
    outlier while its track coasts); two agreeing jumps restart the track, which counts.
    """
    if not result.valid or result.x_mm is None or result.y_mm is None \
            or _NOT_SEEN.intersection(result.flags):
        return []
    return [(float(result.x_mm), float(result.y_mm), result.sigma_mm)]


class ZoneRuntime:
    """Owns the configured zones, the engine and the linker."""

    def __init__(self, zones: Sequence[ZoneConfig], *, source: str = "config",
                 saved_at: float | None = None) -> None:
        self.configs: list[ZoneConfig] = list(zones)
        self.engine = ZoneEngine([z.to_zone() for z in self.configs])
        self.linker = TrackLinker(rejoin_s=max(1.0, self.engine.longest_hold_s))
        self.listeners: list[Listener] = []
        self.states: tuple[ZoneState, ...] = self.engine.states()
        self.source = source
        """Where the running zones came from: ``config``, ``saved`` or ``api``."""
        self.saved_at = saved_at
        self.events_total = 0

    def evaluate(self, result: TrackResult, t_s: float, paused: bool = False
                 ) -> tuple[ZoneState, ...]:
        """Fold in one published result (``t_s``: its Unix time); the zones' states.

        While paused nothing is known, so nothing changes (the zones keep their state).
        """
        if paused:
            return self.states
        observations = self.linker.link(t_s, positions_from_result(result))
        events = self.engine.update(t_s, observations)
        self.engine.forget_tracks(self.linker.alive)
        return self._publish(t_s, events, observations)

    def replace(self, zones: Sequence[ZoneConfig], t_s: float, *, source: str = "api",
                saved_at: float | None = None) -> list[ZoneEvent]:
        """Run these zones from now on (validated by the caller); unchanged zones keep state."""
        removed = tuple(z.id for z in self.configs if z.id not in {n.id for n in zones})
        events = self.engine.set_zones([z.to_zone() for z in zones], t_s)
        self.configs = list(zones)
        self.linker.rejoin_s = max(1.0, self.engine.longest_hold_s)
        self.source, self.saved_at = source, saved_at
        self._publish(t_s, events, [], removed)
        return events

    def stop(self, t_s: float) -> list[ZoneEvent]:
        """Close every occupied zone (the service is stopping)."""
        events = self.engine.stop(t_s)
        self._publish(t_s, events, [])
        return events

    def _publish(self, t_s: float, events: list[ZoneEvent], observations: list[Observation],
                 removed: tuple[str, ...] = ()) -> tuple[ZoneState, ...]:
        states = self.engine.states()
        before = {s.zone_id: s for s in self.states}
        touched = {e.zone_id for e in events}
        changed = tuple(s for s in states if s.zone_id in touched
                        or before.get(s.zone_id) is not s)
        self.states = states
        self.events_total += len(events)
        if not (changed or observations or removed):
            return states
        hidden = {t for s in states for t in s.suppressed}
        update = ZoneUpdate(t_s, tuple(events), states, changed,
                            tuple(o for o in observations if o.track not in hidden), removed)
        for listener in self.listeners:
            try:
                listener(update)
            except Exception:  # a broken consumer must not stop the zones or acquisition
                log.exception("zone listener %r failed", listener)
        return states

    def config(self, zone_id: str) -> ZoneConfig | None:
        return next((z for z in self.configs if z.id == zone_id), None)
