"""The latest snapshot, fanned out to subscribers through one-item slots.

A slow WebSocket client must never grow memory or hold up anyone else, so each subscriber
has a slot of size one: a new snapshot replaces an unsent one and the replacement is
counted as a drop. Publishing is synchronous and O(subscribers); it never waits.

Besides snapshots, a subscriber that asks for them gets events: small messages keyed by what
they are about (``job:<id>``), encoded once for everyone. A newer event for the same key
replaces an unsent one, and at most ``MAX_PENDING_EVENTS`` keys wait, so a client that
never reads holds a bounded number of them.
"""

from __future__ import annotations

import asyncio
import collections
import logging
from collections.abc import Callable, Sequence

from app.service.snapshot import Snapshot

log = logging.getLogger(__name__)

MAX_PENDING_EVENTS = 64
"""Distinct event keys a subscriber may have waiting; the oldest goes first beyond that."""


class Subscription:
    """One subscriber's slot: at most one pending snapshot."""

    def __init__(self, on_drop: Callable[[], None] | None = None, *,
                 events: bool = False) -> None:
        self._pending: Snapshot | None = None
        self._ready = asyncio.Event()
        self._on_drop = on_drop
        self.wants_events = events
        self._events: collections.OrderedDict[str, str] = collections.OrderedDict()
        self.delivered = 0
        self.dropped = 0

    def offer(self, snapshot: Snapshot) -> None:
        """Put the newest snapshot in the slot; an unsent older one is dropped."""
        if self._pending is not None:
            self.dropped += 1
            if self._on_drop is not None:
                self._on_drop()
        self._pending = snapshot
        self._ready.set()

    def offer_event(self, key: str, text: str) -> None:
        """Queue an event message; an unsent one with the same key is replaced."""
        self._events.pop(key, None)
        self._events[key] = text
        while len(self._events) > MAX_PENDING_EVENTS:
            self._events.popitem(last=False)
        self._ready.set()

    def take_events(self) -> Sequence[str]:
        """Every pending event message, oldest first, without waiting."""
        if not self._events:  # the common case, once per frame per client: no allocation
            return ()
        texts = list(self._events.values())
        self._events.clear()
        if self._pending is None:
            self._ready.clear()
        return texts

    async def wait(self) -> None:
        """Until a snapshot or an event is pending (take them with poll / take_events)."""
        while self._pending is None and not self._events:
            self._ready.clear()
            await self._ready.wait()

    def poll(self) -> Snapshot | None:
        """Take the pending snapshot if there is one, without waiting."""
        snapshot, self._pending = self._pending, None
        if snapshot is not None:
            self.delivered += 1
        if not self._events:
            self._ready.clear()
        return snapshot

    async def next(self) -> Snapshot:
        """Wait for and take the newest snapshot not yet taken."""
        while self._pending is None:
            self._ready.clear()
            await self._ready.wait()
        snapshot, self._pending = self._pending, None
        if not self._events:
            self._ready.clear()
        self.delivered += 1
        return snapshot


class Hub:
    """Holds the latest snapshot and hands every new one to each subscriber's slot."""

    def __init__(self, on_drop: Callable[[], None] | None = None) -> None:
        self.latest: Snapshot | None = None
        self._subs: set[Subscription] = set()
        self._listeners: list[Callable[[Snapshot], None]] = []
        self._on_drop = on_drop

    def publish(self, snapshot: Snapshot) -> None:
        """Store the snapshot and offer it to everyone; never blocks."""
        self.latest = snapshot
        for sub in self._subs:
            sub.offer(snapshot)
        for listener in self._listeners:
            try:
                listener(snapshot)
            except Exception:  # a broken view must not stop acquisition
                log.exception("snapshot listener %r failed", listener)

    def publish_event(self, key: str, text: str) -> None:
        """Offer an event message (encoded once) to every subscriber that wants events."""
        for sub in self._subs:
            if sub.wants_events:
                sub.offer_event(key, text)

    def subscribe(self, *, events: bool = False) -> Subscription:
        """A new slot, pre-filled with the latest snapshot so a client draws at once."""
        sub = Subscription(self._on_drop, events=events)
        if self.latest is not None:
            sub.offer(self.latest)
        self._subs.add(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        self._subs.discard(sub)

    def add_listener(self, listener: Callable[[Snapshot], None]) -> None:
        """A synchronous callback per snapshot (the 3D scene's cheap ``publish``)."""
        self._listeners.append(listener)

    @property
    def subscribers(self) -> int:
        return len(self._subs)
