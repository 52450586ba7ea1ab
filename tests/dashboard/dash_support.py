"""Shared by the dashboard tests: the service on a simulated rig, Chromium, page helpers."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "app"))
from svc_helpers import FAST_BACKOFF, live_server, make_settings

from app.service.acquisition import Backoff
from app.service.sources import SimRig, sim_rig
from app.web.main import create_app
from drivers.sim.scene import Scene

CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
"""Software WebGL (SwiftShader), as on a cheap laptop without a usable GPU."""


def launch_chromium(pw: Any) -> Any:
    return pw.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)


def sim_app(tmp_path: Path, firmware: Any, scene: Scene | None = None,
            backoff: Backoff = FAST_BACKOFF, **settings: Any) -> tuple[Any, SimRig]:
    """The service on the simulated rig in this process, and the rig (its emulated buses
    take faults). A still target at (470, 500) unless ``scene``; the simulator's ideal
    physics: these tests are about the page, not the tracking's accuracy."""
    config = make_settings(tmp_path, **settings)
    rig = sim_rig(config, firmware, scene=scene or Scene.paper_rig(
        target_xy_mm=(470.0, 500.0), physics="ideal"))
    app = create_app(config, "sim", sources=lambda: rig.sources, backoff=backoff)
    return app, rig


@contextmanager
def served(tmp_path: Path, firmware: Any, scene: Scene | None = None,
           backoff: Backoff = FAST_BACKOFF, **settings: Any) -> Iterator[tuple[str, SimRig]]:
    """:func:`sim_app` behind uvicorn on 127.0.0.1 (an ephemeral port): its URL and rig."""
    app, rig = sim_app(tmp_path, firmware, scene, backoff, **settings)
    with live_server(app) as url:
        yield url, rig


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class ServeProcess:
    """``tof-tracker serve`` as a user starts it, on a port chosen here so that it can be
    stopped, frozen (SIGSTOP: the socket stays open, nothing is sent) and started again on
    the same port."""

    def __init__(self, data_dir: Path, *args: str, port: int | None = None) -> None:
        self.port = port or free_port()
        self.args = ["serve", "--host", "127.0.0.1", "--port", str(self.port),
                     "--data-dir", str(data_dir), *args]
        self.data_dir = data_dir
        self.proc: subprocess.Popen[bytes] | None = None
        self.log = data_dir / "serve.log"

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 60.0) -> None:
        env = {k: v for k, v in os.environ.items() if not k.startswith("TOF_TRACKER_")}
        with self.log.open("ab") as log:  # a file, not a pipe: a full pipe stalls serve
            self.proc = subprocess.Popen([sys.executable, "-m", "app", *self.args], env=env,
                                         cwd=self.data_dir, stdout=subprocess.DEVNULL,
                                         stderr=log)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, self.log.read_text()
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{self.url}/api/health", timeout=1).status_code == 200:
                    return
            time.sleep(0.2)
        raise AssertionError(f"serve did not become healthy: {self.log.read_text()}")

    def freeze(self) -> None:
        assert self.proc is not None
        os.kill(self.proc.pid, signal.SIGSTOP)

    def thaw(self) -> None:
        assert self.proc is not None
        os.kill(self.proc.pid, signal.SIGCONT)

    def stop(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGCONT)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def open_page(browser: Any, url: str, *, width: int = 1280, height: int = 900,
              path: str = "/", color_scheme: str = "dark", wait_live: bool = True,
              init_script: str | None = None) -> Any:
    """A new tab on ``url`` that collects its script errors in ``page.errors``
    (``init_script`` runs before the page's own scripts)."""
    context = browser.new_context(viewport={"width": width, "height": height},
                                  color_scheme=color_scheme, accept_downloads=True)
    if init_script is not None:
        context.add_init_script(init_script)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(url + path)
    if wait_live:
        page.wait_for_function("document.body.dataset.link === 'live'", timeout=30000)
    page.errors = errors
    return page


def show_tab(page: Any, name: str) -> None:
    page.click(f"#tabs [data-tab='{name}']")
    page.wait_for_function(f"document.body.dataset.tab === '{name}'", timeout=5000)
