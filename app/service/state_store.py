"""What the service learns and keeps across restarts, under ``Settings.state_dir()``.

The background model depends on the zone count, so it is stored per resolution. Writes go
to a temporary file first and are renamed into place, so a crash never leaves half a file.
"""

from __future__ import annotations

import json
import logging
import os
import re
from pathlib import Path
from typing import Any

import orjson

log = logging.getLogger(__name__)

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")


class StateStore:
    """Small JSON documents in one directory (created on first write)."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def background_path(self, resolution: int) -> Path:
        return self.root / f"background-{resolution}.json"

    def save_background(self, resolution: int, data: dict[str, Any]) -> Path:
        return self._write(self.background_path(resolution), data)

    def load_background(self, resolution: int) -> dict[str, Any] | None:
        path = self.background_path(resolution)
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            log.warning("ignoring unreadable background model %s: %s", path, exc)
            return None
        return data if isinstance(data, dict) else None

    def recordings_dir(self) -> Path:
        return self.root / "recordings"

    def recording_path(self, name: str) -> Path:
        """A recording file inside the recordings directory; refuses anything path-like."""
        if not _NAME.match(name) or ".." in name:
            raise ValueError(f"recording name {name!r}: use 1-100 letters, digits, '.', '_' "
                             "or '-' (no '/' or '..')")
        if not (name.endswith(".jsonl") or name.endswith(".jsonl.gz")):
            name += ".jsonl"
        path = self.recordings_dir() / name
        if path.resolve().parent != self.recordings_dir().resolve():
            raise ValueError(f"recording name {name!r} leaves the recordings directory")
        return path

    def document_path(self, name: str) -> Path:
        return self.root / name

    def write_document(self, name: str, data: dict[str, Any]) -> Path:
        """Write ``<root>/<name>`` atomically and durably (fsync before the rename); raises
        OSError (disk full, read-only) with the file left as it was."""
        return self._write(self.document_path(name), data, durable=True)

    def read_document(self, name: str) -> dict[str, Any] | None:
        """``<root>/<name>`` as a JSON object; None when absent; ValueError/OSError when
        unreadable (the caller decides what that means)."""
        path = self.document_path(name)
        if not path.is_file():
            return None
        data = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict):
            raise ValueError(f"{path}: not a JSON object")
        return data

    def _write(self, path: Path, data: dict[str, Any], durable: bool = False) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        try:
            with tmp.open("wb") as handle:
                handle.write(orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY))
                if durable:
                    handle.flush()
                    os.fsync(handle.fileno())
            os.replace(tmp, path)
        except OSError:
            tmp.unlink(missing_ok=True)
            raise
        return path
