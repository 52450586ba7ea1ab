"""Shared by the tests that run the service: its settings, and a heap as quiet as serve's."""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from app.config import Settings, load_settings


def make_settings(tmp_path: Path, **values: Any) -> Settings:
    """Settings from keywords only (no env, no files), state kept in ``tmp_path``, no 3D."""
    values.setdefault("data_dir", tmp_path)
    values.setdefault("enable_3d", False)
    return load_settings(values, use_env=False, search_default_files=False).settings


@contextmanager
def frozen_heap() -> Iterator[None]:
    """Exempt everything allocated so far from garbage collection, as ``serve`` does at
    start-up: a full collection of the test runner's whole heap stalls every thread for
    tens of milliseconds, long enough to lose a chip frame in a test that counts them."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()
