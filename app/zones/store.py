"""Zones drawn on the dashboard, kept across restarts in ``<state dir>/zones.json``.

Which zones run at start: the saved ones, unless the config file's ``[[zones]]`` changed
since they were saved (each save records a digest of the config's zones): an edit of the
config file is newer than the dashboard's zones and wins, and the log says so. The same
file format is the dashboard's export (a backup) and what its import reads.
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import orjson
from pydantic import TypeAdapter, ValidationError

from app.service.state_store import StateStore
from app.zones.config import ZoneConfig, zones_problem
from tracking.geometry import Rig

log = logging.getLogger(__name__)

FILE_NAME = "zones.json"
FORMAT = "tof-tracker-zones"
VERSION = 1
_ZONES = TypeAdapter(list[ZoneConfig])

Source = Literal["config", "saved"]


def config_digest(zones: Sequence[ZoneConfig]) -> str:
    """A fingerprint of a zone list (sha256 of its canonical JSON)."""
    data = [z.model_dump(mode="json") for z in zones]
    return hashlib.sha256(orjson.dumps(data, option=orjson.OPT_SORT_KEYS)).hexdigest()


def document(zones: Sequence[ZoneConfig], digest: str, saved_at: float) -> dict[str, Any]:
    """The file's content (also the dashboard's export)."""
    return {"format": FORMAT, "version": VERSION, "saved_at": round(saved_at, 3),
            "config_digest": digest, "zones": [z.model_dump(mode="json") for z in zones]}


@dataclass(frozen=True)
class StartupZones:
    zones: list[ZoneConfig]
    source: Source
    saved_at: float | None


class ZoneFile:
    """Reads and writes ``zones.json`` in the state directory."""

    def __init__(self, store: StateStore) -> None:
        self.store = store

    @property
    def path(self) -> Path:
        return self.store.document_path(FILE_NAME)

    def save(self, zones: Sequence[ZoneConfig], digest: str) -> float:
        """Write the zones durably, read them back, and return the save time.

        Raises OSError when the disk refuses, or ValueError when what was read back differs:
        the caller must not report "saved" then.
        """
        saved_at = time.time()
        self.store.write_document(FILE_NAME, document(zones, digest, saved_at))
        back = self.store.read_document(FILE_NAME)
        if back is None or _ZONES.validate_python(back.get("zones")) != list(zones):
            raise ValueError(f"{self.path}: read back different zones than were written")
        return saved_at

    def choose(self, config_zones: list[ZoneConfig], rig: Rig) -> StartupZones:
        """The zones to run at start (see the module docstring); logs the decision."""
        try:
            data = self.store.read_document(FILE_NAME)
        except (OSError, ValueError) as exc:
            log.warning("ignoring unreadable %s (%s); using the config file's zones",
                        self.path, exc)
            return StartupZones(config_zones, "config", None)
        if data is None:
            return StartupZones(config_zones, "config", None)
        try:
            saved = _ZONES.validate_python(data.get("zones"))
        except ValidationError as exc:
            log.warning("ignoring %s: %s; using the config file's zones", self.path,
                        exc.errors()[0]["msg"].removeprefix("Value error, "))
            return StartupZones(config_zones, "config", None)
        if data.get("config_digest") != config_digest(config_zones):
            log.warning("the config file's [[zones]] changed since zones were saved from the "
                        "dashboard; running the config file's %d zone(s) (%s is replaced at "
                        "the next save)", len(config_zones), self.path)
            return StartupZones(config_zones, "config", None)
        problem = zones_problem(saved, rig)
        if problem is not None:
            log.warning("ignoring %s: %s; using the config file's zones", self.path, problem[1])
            return StartupZones(config_zones, "config", None)
        saved_at = data.get("saved_at")
        log.info("running %d zone(s) saved from the dashboard (%s)", len(saved), self.path)
        return StartupZones(saved, "saved", float(saved_at) if isinstance(
            saved_at, int | float) else None)
