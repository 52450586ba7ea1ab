"""The viser server starts and stops with the service: no stray threads, port freed, a busy
port refused loudly, 32-bit ARM refused with the fix, and the client served offline."""

from __future__ import annotations

import re
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from scene3d_support import wait_until

from app.config import Settings
from app.scene3d.server import Scene3D, Scene3DError, check_client_bundled, check_platform


def _connectable(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1.0):
            return True
    except OSError:
        return False


def _thread_ids() -> set[int]:
    return {t.ident for t in threading.enumerate() if t.ident is not None}


def test_start_stop_twice_leaves_no_threads_and_frees_the_port(settings: Settings) -> None:
    before = _thread_ids()
    for _ in range(2):
        scene = Scene3D(settings, settings.rig(), None, host="127.0.0.1", port=0)
        scene.start()
        port = scene.port
        assert port > 0 and _connectable(port)
        assert len(_thread_ids() - before) >= 2  # viser's loop thread + our publisher
        scene.stop()
        assert not scene.running
        assert not _connectable(port)
        # No thread started here is left (viser shuts its callback pool without waiting,
        # so its idle workers may take a moment to leave).
        assert wait_until(lambda: _thread_ids() <= before), threading.enumerate()
    scene.stop()  # a second stop is harmless


@pytest.fixture
def busy_port() -> Iterator[int]:
    """A 127.0.0.1 port another socket is listening on for the whole test."""
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        yield holder.getsockname()[1]


def test_busy_port_is_refused_naming_the_port(settings: Settings, busy_port: int) -> None:
    before = _thread_ids()
    scene = Scene3D(settings, settings.rig(), None, host="127.0.0.1", port=busy_port)
    with pytest.raises(Scene3DError, match=rf"viser port {busy_port} .*already in use.*"
                                           r"--viser-port.*--no-3d"):
        scene.start()
    assert not scene.running
    assert wait_until(lambda: _thread_ids() <= before)


def test_viser_port_hop_is_undone_and_reported(settings: Settings, busy_port: int,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """Second line of defence: if the port is taken between our check and viser's bind,
    viser hops to the next port; we stop it there and raise instead of serving."""
    monkeypatch.setattr("app.scene3d.server.check_port_free", lambda host, port: None)
    before = _thread_ids()
    scene = Scene3D(settings, settings.rig(), None, host="127.0.0.1", port=busy_port)
    with pytest.raises(Scene3DError, match=rf"viser port {busy_port} .*would have moved to "
                                           r"(\d+)") as info:
        scene.start()
    hopped = int(re.search(r"moved to (\d+)", str(info.value)).group(1))  # type: ignore[union-attr]
    assert hopped != busy_port
    assert not scene.running
    assert not _connectable(hopped)
    assert wait_until(lambda: _thread_ids() <= before)


def test_configured_port_is_used_exactly(settings: Settings) -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        free = probe.getsockname()[1]
    scene = Scene3D(settings, settings.rig(), None, host="127.0.0.1", port=free)
    scene.start()
    try:
        assert scene.port == free
    finally:
        scene.stop()


@pytest.mark.parametrize("machine", ["armv7l", "armv6l", "ARMV7L"])
def test_32bit_arm_is_refused_with_the_fix(machine: str) -> None:
    with pytest.raises(Scene3DError, match=r"32-bit ARM.*64-bit Raspberry Pi OS.*--no-3d"):
        check_platform(machine)


@pytest.mark.parametrize("machine", ["aarch64", "x86_64", "arm64"])
def test_64bit_platforms_are_accepted(machine: str) -> None:
    check_platform(machine)


def test_start_refuses_on_32bit_arm(settings: Settings, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("platform.machine", lambda: "armv7l")
    scene = Scene3D(settings, settings.rig(), None, host="127.0.0.1", port=0)
    with pytest.raises(Scene3DError, match="--no-3d"):
        scene.start()
    assert not scene.running


URL_IN_LOADING_ATTR = re.compile(
    r"""<(?:script|link|img|iframe|source|video|audio)\b[^>]*\b(?:src|href)\s*=\s*["']?"""
    r"""(https?:)?//""", re.IGNORECASE)
CSS_REMOTE = re.compile(r"""(?:url\(\s*["']?|@import\s+["'])(https?:)?//""", re.IGNORECASE)


def test_client_page_is_served_locally_and_loads_nothing_remote(scene: Scene3D) -> None:
    response = httpx.get(f"http://127.0.0.1:{scene.port}/", timeout=10.0)
    assert response.status_code == 200
    html = response.text
    assert "<html" in html.lower() and len(html) > 100_000  # the packaged client build
    # Nothing the page fetches at load points off this server: no remote script, style,
    # image or frame, no CSS import or url() to an http(s) host.
    assert URL_IN_LOADING_ATTR.search(html) is None
    assert CSS_REMOTE.search(html) is None


def test_installed_viser_ships_its_client_and_a_missing_bundle_is_refused(
        tmp_path: Path) -> None:
    import viser

    check_client_bundled(Path(viser.__file__).resolve().parent)  # this install is complete
    fake = tmp_path / "site-packages" / "viser"
    (fake / "client").mkdir(parents=True)
    with pytest.raises(Scene3DError, match=r"client bundle is not installed.*--no-3d"):
        check_client_bundled(fake)
    source_checkout = tmp_path / "src" / "viser"
    (source_checkout / "client" / "build").mkdir(parents=True)
    (source_checkout / "client" / "build" / "index.html").write_text("<html></html>")
    with pytest.raises(Scene3DError, match="npm"):
        check_client_bundled(source_checkout)
