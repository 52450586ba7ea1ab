"""What waits to be sent to the broker: one slot per topic, the newest message wins.

Every topic the rig publishes is a state (position, presence, a zone, a config), so an
unsent older message for a topic is worthless once a newer one exists. Keying pending
messages by topic bounds the outbox by the number of topics, however long the broker is
away or however slowly it reads: nothing grows.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

MAX_TOPICS = 4096
"""Hard cap on distinct pending topics (far above what a rig has: ~20 plus 2 per zone)."""


@dataclass(frozen=True)
class Message:
    """One MQTT publication. An empty retained payload deletes the retained message."""

    topic: str
    payload: bytes
    retain: bool = True
    qos: int = 1


class Outbox:
    """Pending messages in first-queued order; ``put`` never blocks and never grows past
    one message per topic (``replaced`` counts the superseded ones)."""

    def __init__(self, max_topics: int = MAX_TOPICS) -> None:
        self._pending: dict[str, Message] = {}
        self._ready = asyncio.Event()
        self._max_topics = max_topics
        self.replaced = 0
        self.evicted = 0

    def __len__(self) -> int:
        return len(self._pending)

    def put(self, message: Message) -> None:
        """Queue ``message``, replacing an unsent one for the same topic (keeping its turn)."""
        if message.topic in self._pending:
            self.replaced += 1
        elif len(self._pending) >= self._max_topics:
            del self._pending[next(iter(self._pending))]
            self.evicted += 1
        self._pending[message.topic] = message
        self._ready.set()

    def put_back(self, message: Message) -> None:
        """Return a message that could not be sent, unless a newer one took its topic."""
        if message.topic not in self._pending:
            self._pending = {message.topic: message, **self._pending}
            self._ready.set()

    def pop(self) -> Message | None:
        """The oldest pending message, or None."""
        if not self._pending:
            self._ready.clear()
            return None
        topic = next(iter(self._pending))
        return self._pending.pop(topic)

    async def get(self) -> Message:
        """Wait for and take the oldest pending message."""
        while True:
            message = self.pop()
            if message is not None:
                return message
            await self._ready.wait()

    def pending_topics(self) -> list[str]:
        return list(self._pending)
