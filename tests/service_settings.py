"""Settings for the tests that build the service: keywords only, state in a temp dir."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from app.config import Settings, load_settings


def make_settings(tmp_path: Path, **values: Any) -> Settings:
    """Settings from keywords only (no env, no files), state kept in ``tmp_path``, no 3D."""
    values.setdefault("data_dir", tmp_path)
    values.setdefault("enable_3d", False)
    return load_settings(values, use_env=False, search_default_files=False).settings
