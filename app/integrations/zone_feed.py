"""The publisher's view of the zones: the current list with each zone's occupancy.

Anything with ``zone_states()`` will do; the publisher polls it with every snapshot (so a
zone list replaced at run time, or a zone turning on, reaches the broker within a frame)
and a feed may also call :meth:`MqttPublisher.zones_changed` to push a change at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class ZoneState:
    """One zone as MQTT carries it: ``id`` (topics, unique_id), ``name``, ``occupied``."""

    id: str
    name: str
    occupied: bool


class ZoneFeed(Protocol):
    def zone_states(self) -> Sequence[ZoneState]:
        """Every configured zone, in display order."""
        ...
