"""Shared by the dashboard tests: the service on a simulated rig, Chromium, page helpers."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "app"))
from svc_helpers import FAST_BACKOFF, live_server, make_settings

from app.service.sources import sim_rig
from app.web.main import create_app
from drivers.sim.scene import Scene

CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
"""Software WebGL (SwiftShader), as on a cheap laptop without a usable GPU."""


def launch_chromium(pw: Any) -> Any:
    return pw.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)


def sim_app(tmp_path: Path, firmware: Any, scene: Scene | None = None, **settings: Any) -> Any:
    """The service on the simulated rig in this process (a still target at (470, 500) unless
    ``scene``; the simulator's ideal physics: these tests are about the page)."""
    config = make_settings(tmp_path, **settings)
    rig = sim_rig(config, firmware, scene=scene or Scene.paper_rig(
        target_xy_mm=(470.0, 500.0), physics="ideal"))
    return create_app(config, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)


@contextmanager
def served(tmp_path: Path, firmware: Any, scene: Scene | None = None,
           **settings: Any) -> Iterator[str]:
    """:func:`sim_app` behind uvicorn on 127.0.0.1 (an ephemeral port); yields its URL."""
    with live_server(sim_app(tmp_path, firmware, scene, **settings)) as url:
        yield url


def open_page(browser: Any, url: str, *, width: int = 1280, height: int = 900,
              path: str = "/") -> Any:
    """A page on ``url`` that collects its script errors in ``page.errors``, once live."""
    page = browser.new_page(viewport={"width": width, "height": height})
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(url + path)
    page.wait_for_function("document.body.dataset.link === 'live'", timeout=20000)
    page.errors = errors
    return page
