"""Fixtures for the 3D scene: settings and a started Scene3D on an ephemeral port."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from app.config import Settings, _bare_settings
from app.scene3d.server import Scene3D


@pytest.fixture
def settings() -> Settings:
    return _bare_settings()


@pytest.fixture
def scene(settings: Settings) -> Iterator[Scene3D]:
    """A started view-only Scene3D on an ephemeral port, stopped afterwards; it draws with
    no browser attached, so tests can read the nodes."""
    s = Scene3D(settings, settings.rig(), None, port=0, host="127.0.0.1",
                draw_without_viewers=True)
    s.start()
    yield s
    s.stop()
