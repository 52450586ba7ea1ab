"""Fixtures for the dashboard tests: the firmware bundle and Debian's Chromium."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from dash_support import launch_chromium

from drivers.firmware import load_firmware


@pytest.fixture(scope="session")
def firmware() -> Any:
    """The firmware bundle the emulated chips accept (from the installed package)."""
    return load_firmware(None, None)


@pytest.fixture
def browser() -> Iterator[Any]:
    """Debian's Chromium (software rendering, no network beyond this machine)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        chromium = launch_chromium(pw)
        try:
            yield chromium
        finally:
            chromium.close()
