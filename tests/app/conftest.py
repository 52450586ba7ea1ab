"""Fixtures for the service tests: a sim app through the real driver and emulator."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from svc_helpers import FAST_BACKOFF, both_ok, make_settings, static_rig, wait_for

from app.web.main import create_app
from drivers.firmware import load_firmware


@pytest.fixture(scope="session")
def firmware() -> Any:
    """The firmware bundle the emulated chips accept (from the installed package)."""
    return load_firmware(None, None)


@pytest.fixture
def sim_client(tmp_path: Path, firmware: Any) -> Iterator[TestClient]:
    """The service on the simulated rig (static target at (470, 500)), both sensors ok."""
    settings = make_settings(tmp_path)
    rig = static_rig(settings, firmware)
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)
    with TestClient(app) as client:
        wait_for(client, both_ok)
        yield client
