"""The latest snapshot, fanned out to subscribers through one-item slots.

A slow WebSocket client must never grow memory or hold up anyone else, so each subscriber
has a slot of size one: a new snapshot replaces an unsent one and the replacement is
counted as a drop. Publishing is synchronous and O(subscribers); it never waits.

Messages that are not snapshots (a zone changing state) must not be replaced by the next
one, so :meth:`Hub.broadcast` queues them per subscriber, up to :data:`MESSAGE_QUEUE`;
beyond that the oldest is dropped and counted.
"""

from __future__ import annotations

import asyncio
import collections
import logging
from collections.abc import Callable

from app.service.snapshot import Snapshot

log = logging.getLogger(__name__)

MESSAGE_QUEUE = 256
"""Broadcast messages one subscriber may have waiting."""


class Subscription:
    """One subscriber's slot: at most one pending snapshot."""

    def __init__(self, on_drop: Callable[[], None] | None = None) -> None:
        self._pending: Snapshot | None = None
        self._ready = asyncio.Event()
        self._on_drop = on_drop
        self._messages: collections.deque[str] = collections.deque()
        self.delivered = 0
        self.dropped = 0
        self.messages_dropped = 0

    def push(self, text: str) -> None:
        """Queue an encoded message (kept in order; the oldest goes when the queue is full)."""
        if len(self._messages) >= MESSAGE_QUEUE:
            self._messages.popleft()
            self.messages_dropped += 1
        self._messages.append(text)
        self._ready.set()

    def take_messages(self) -> list[str]:
        """Every queued message, oldest first."""
        out = list(self._messages)
        self._messages.clear()
        return out

    async def wait(self) -> None:
        """Wait until a snapshot or a message is pending (does not take either)."""
        while self._pending is None and not self._messages:
            self._ready.clear()
            await self._ready.wait()

    def offer(self, snapshot: Snapshot) -> None:
        """Put the newest snapshot in the slot; an unsent older one is dropped."""
        if self._pending is not None:
            self.dropped += 1
            if self._on_drop is not None:
                self._on_drop()
        self._pending = snapshot
        self._ready.set()

    def poll(self) -> Snapshot | None:
        """Take the pending snapshot if there is one, without waiting."""
        snapshot, self._pending = self._pending, None
        if snapshot is not None:
            self.delivered += 1
        self._ready.clear()
        return snapshot

    async def next(self) -> Snapshot:
        """Wait for and take the newest snapshot not yet taken."""
        while self._pending is None:
            self._ready.clear()
            await self._ready.wait()
        snapshot, self._pending = self._pending, None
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

    def broadcast(self, text: str) -> None:
        """Queue an encoded message for every subscriber; never blocks."""
        for sub in self._subs:
            sub.push(text)

    def subscribe(self) -> Subscription:
        """A new slot, pre-filled with the latest snapshot so a client draws at once."""
        sub = Subscription(self._on_drop)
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
