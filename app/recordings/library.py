"""The recordings the service made, in ``<state dir>/recordings``, within a size budget.

Names are checked by :meth:`StateStore.recording_path` (letters, digits, ``.``, ``_``,
``-``; nothing path-like), so a name from a URL can never reach outside the directory.
The budget (``recordings_max_mb``) bounds the directory: a new recording is refused when
it is full, and a running one stops when it fills it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from app.service.control import ControlError
from app.service.state_store import StateStore

log = logging.getLogger(__name__)

SUFFIXES = (".jsonl", ".jsonl.gz")


@dataclass(frozen=True)
class RecordingFile:
    """One recording on disk."""

    name: str
    bytes: int
    modified: float
    """Unix time of the last write."""


class RecordingLibrary:
    """List, find, delete and budget the recordings directory."""

    def __init__(self, store: StateStore, max_bytes: int) -> None:
        self.store = store
        self.max_bytes = max_bytes

    @property
    def root(self) -> Path:
        return self.store.recordings_dir()

    def files(self) -> list[RecordingFile]:
        """Every recording, newest first."""
        if not self.root.is_dir():
            return []
        found = []
        for path in self.root.iterdir():
            if not path.is_file() or not path.name.endswith(SUFFIXES):
                continue
            try:
                stat = path.stat()
            except OSError:  # deleted meanwhile
                continue
            found.append(RecordingFile(path.name, stat.st_size, stat.st_mtime))
        return sorted(found, key=lambda f: (f.modified, f.name), reverse=True)

    def used_bytes(self) -> int:
        return sum(f.bytes for f in self.files())

    def _checked(self, name: str) -> Path:
        try:
            return self.store.recording_path(name)
        except ValueError as exc:
            raise ControlError(str(exc), status=422, fields={"name": str(exc)}) from None

    def existing(self, name: str) -> Path:
        """The file of recording ``name``; 404 when there is none."""
        path = self._checked(name)
        if not path.is_file():
            raise ControlError(f"no recording {name!r}: GET /api/recordings lists them",
                               status=404)
        return path

    def new_path(self, name: str) -> Path:
        """Where a new recording ``name`` goes; refused when taken or the budget is full."""
        path = self._checked(name)
        if path.exists():
            raise ControlError(f"{path.name} exists; choose another name or delete it "
                               f"(DELETE /api/recordings/{path.name})", status=409,
                               fields={"name": "exists"})
        used = self.used_bytes()
        if used >= self.max_bytes:
            raise ControlError(
                f"recordings use {used / 1e6:.1f} MB of the {self.max_bytes / 1e6:.0f} MB "
                "allowed (recordings_max_mb): delete some (DELETE /api/recordings/{name})",
                status=409)
        return path

    def delete(self, name: str) -> None:
        path = self.existing(name)
        path.unlink()
        log.info("recording %s deleted", path)
