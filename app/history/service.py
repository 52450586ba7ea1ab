"""The history's part of the service: the store's writer thread, its reader, its recorder."""

from __future__ import annotations

import asyncio
from pathlib import Path

from app.history.config import HistoryConfig
from app.history.queries import HistoryReader
from app.history.recorder import HistoryRecorder
from app.history.store import HistoryStore

DEFAULT_FILE = "history.sqlite3"


class HistoryService:
    """Writer thread started with the service and stopped (flushed) after acquisition."""

    def __init__(self, config: HistoryConfig, state_dir: Path, *, writable: bool = True) -> None:
        self.config = config
        self.writable = writable
        self.path = config.path or state_dir / DEFAULT_FILE
        self.store = HistoryStore(self.path, retention_days=config.retention_days,
                                  max_mb=config.max_mb)
        self.reader = HistoryReader(self.path)
        self.recorder = HistoryRecorder(self.store, config.rate_hz)
        if not writable:
            self.store.read_only("a replay does not write history (its positions are not "
                                 "live); the stored history stays readable")

    def start(self) -> None:
        self.store.start()

    async def stop(self) -> None:
        await asyncio.to_thread(self.store.close)
