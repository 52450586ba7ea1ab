"""Fixtures for the MQTT tests: real Debian mosquitto brokers on free 127.0.0.1 ports.

Under CI=true a missing broker fails the tests (``.ci/run`` installs it); elsewhere the
broker tests skip with the command that installs it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from mqtt_support import PASSWORD, make_tls_files
from service_support import make_settings

from app.benchmarks import mosquitto
from app.benchmarks.mosquitto import Mosquitto, TlsFiles
from tracking.geometry import Rig


def _need_mosquitto() -> None:
    if mosquitto.available():
        return
    if os.environ.get("CI", "").lower() in {"1", "true", "yes"}:
        pytest.fail("CI=true but /usr/sbin/mosquitto is missing: the MQTT tests must run in CI")
    pytest.skip("needs Debian's mosquitto (apt-get install mosquitto)")


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Mosquitto]:
    """An anonymous broker without persistence."""
    _need_mosquitto()
    with Mosquitto(tmp_path / "broker") as b:
        yield b


@pytest.fixture
def auth_broker(tmp_path: Path) -> Iterator[Mosquitto]:
    """A broker that admits only user ``rig`` with :data:`PASSWORD`."""
    _need_mosquitto()
    with Mosquitto(tmp_path / "auth-broker", users={"rig": PASSWORD}) as b:
        yield b


@pytest.fixture
def tls_files(tmp_path: Path) -> TlsFiles:
    return make_tls_files(tmp_path / "tls")


@pytest.fixture
def tls_broker(tmp_path: Path, tls_files: TlsFiles) -> Iterator[Mosquitto]:
    """A broker whose only listener speaks TLS with a certificate from a throwaway CA."""
    _need_mosquitto()
    with Mosquitto(tmp_path / "tls-broker", tls=tls_files) as b:
        yield b


@pytest.fixture
def rig(tmp_path: Path) -> Rig:
    return make_settings(tmp_path).rig()
