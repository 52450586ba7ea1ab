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

    def _write(self, path: Path, data: dict[str, Any]) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_bytes(orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY))
        os.replace(tmp, path)
        return path
