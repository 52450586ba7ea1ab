"""Shared fixtures. Browser tests need Debian's Chromium; under CI=true they must run."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"


def pytest_runtest_setup(item: pytest.Item) -> None:
    if "browser" not in item.keywords or CHROMIUM.exists():
        return
    if os.environ.get("CI", "").lower() in {"1", "true", "yes"}:
        pytest.fail("CI=true but /usr/bin/chromium is missing: browser tests must run in CI")
    pytest.skip("needs Debian's Chromium at /usr/bin/chromium (apt-get install chromium)")


@pytest.fixture
def artifacts_dir() -> Path:
    """Where tests leave screenshots and other artifacts for humans to look at."""
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture(autouse=True)
def _restore_logging() -> Iterator[None]:
    """``app.cli.main()`` installs a log handler on the captured stderr; drop it after each
    test so the next test's output is not written to a closed capture."""
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
