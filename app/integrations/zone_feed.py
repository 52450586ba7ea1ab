"""The publisher's view of the zones: the current list with each zone's occupancy.

Anything with ``zone_states()`` will do; the publisher polls it with every snapshot (so a
zone list replaced at run time, or a zone turning on, reaches the broker within a frame)
and a feed may also call :meth:`MqttPublisher.zones_changed` to push a change at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from app.zones.runtime import ZoneRuntime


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


class RuntimeZones:
    """The zone engine's running zones (``app.zones``) as a :class:`ZoneFeed`.

    Every kind of zone (presence, entry, exclusion) is one occupancy sensor; an unnamed
    zone is shown by its id.
    """

    def __init__(self, runtime: ZoneRuntime) -> None:
        self.runtime = runtime

    def zone_states(self) -> list[ZoneState]:
        occupied = {s.zone_id: s.occupied for s in self.runtime.states}
        return [ZoneState(z.id, z.name or z.id, occupied.get(z.id, False))
                for z in self.runtime.configs]
