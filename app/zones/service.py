"""The zones' part of the service: which zones run at start, and replacing them live.

``PUT /api/zones`` goes through :meth:`ZoneService.replace`: validate against the running
rig, save durably, and only then switch the running zones, so a refused or unsaved request
leaves everything as it was (users of other zone editors report "saved" when nothing was).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable, Sequence

from app.service.control import ControlError
from app.service.state_store import StateStore
from app.zones.config import ZoneConfig, zones_problem
from app.zones.runtime import ZoneRuntime
from app.zones.store import ZoneFile, config_digest
from tracking.geometry import Rig
from tracking.zones import visible_to_rig

log = logging.getLogger(__name__)


class ZoneService:
    """Owns the zone runtime and the zones file."""

    def __init__(self, config_zones: Sequence[ZoneConfig], rig: Rig, store: StateStore) -> None:
        self.file = ZoneFile(store)
        self.config_digest = config_digest(config_zones)
        start = self.file.choose(list(config_zones), rig)
        for zone in start.zones:  # a replay's rig may differ from the configured one
            if not visible_to_rig(zone.points_mm, rig):
                log.warning("zone %r lies outside what this rig's sensors can see; it will "
                            "stay empty", zone.id)
        self.runtime = ZoneRuntime(start.zones, source=start.source, saved_at=start.saved_at)
        self.on_replaced: list[Callable[[list[ZoneConfig]], None]] = []
        self._lock = asyncio.Lock()

    async def replace(self, zones: list[ZoneConfig], rig: Rig) -> None:
        """Check, save, then run ``zones``; ControlError (422 / 503) changes nothing."""
        problem = zones_problem(zones, rig)
        if problem is not None:
            field, message = problem
            raise ControlError(message, status=422, fields={field: message})
        async with self._lock:
            try:
                saved_at = await asyncio.to_thread(self.file.save, zones, self.config_digest)
            except (OSError, ValueError) as exc:
                why = getattr(exc, "strerror", None) or str(exc)
                log.error("zones not saved to %s: %s", self.file.path, why)
                raise ControlError(f"could not save the zones to {self.file.path} ({why}); "
                                   "the running zones are unchanged", status=503) from None
            self.runtime.replace(zones, time.time(), source="api", saved_at=saved_at)
        log.info("zones replaced: %s", ", ".join(f"{z.id} ({z.kind})" for z in zones) or "none")
        for listener in self.on_replaced:
            try:
                listener(zones)
            except Exception:
                log.exception("zone replacement listener failed")
