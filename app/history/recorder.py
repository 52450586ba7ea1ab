"""Feeds the history store from zone updates: every event, and positions downsampled.

A zone-runtime listener (it runs on the event loop): it only decides what to keep and hands
rows to the store's bounded queue.
"""

from __future__ import annotations

from collections.abc import Sequence

from app.history.store import EventRow, HistoryStore, PositionRow, ZoneRow
from app.zones.config import ZoneConfig
from app.zones.runtime import ZoneUpdate

FORGET_AFTER_S = 10.0
"""A track's downsampling clock is dropped after this long unseen (bounded memory)."""


class HistoryRecorder:
    """Keeps at most ``rate_hz`` positions per second and track, and every zone event."""

    def __init__(self, store: HistoryStore, rate_hz: float) -> None:
        self.store = store
        self.period_s = 1.0 / rate_hz
        self._due: dict[int, tuple[float, float]] = {}
        """track -> (next sample due, last seen), Unix seconds."""

    def __call__(self, update: ZoneUpdate) -> None:
        for e in update.events:
            self.store.put_event(EventRow(e.t_s, e.zone_id, e.kind, e.track, e.cause, e.reason))
        t = update.t_s
        for o in update.visible:
            due, _ = self._due.get(o.track, (t, t))
            if t + 1e-6 < due:
                self._due[o.track] = (due, t)
                continue
            # the next sample one period after this one's slot, so a late frame does not
            # shift the grid (the average rate stays exact), but never sooner than half a
            # period after this one; a long gap restarts the grid
            if t - due < self.period_s:
                nxt = max(due + self.period_s, t + 0.5 * self.period_s)
            else:
                nxt = t + self.period_s
            self._due[o.track] = (nxt, t)
            self.store.put_position(PositionRow(t, o.track, o.x_mm, o.y_mm, o.sigma_mm,
                                                self.period_s))
        if len(self._due) > 8:
            self._due = {k: v for k, v in self._due.items() if t - v[1] <= FORGET_AFTER_S}

    def zones_changed(self, zones: Sequence[ZoneConfig]) -> None:
        """Remember the zones' names and kinds (occupancy names zones removed since)."""
        self.store.put_zones([ZoneRow(z.id, z.label, z.kind) for z in zones])
