"""Helpers for the service tests: settings, a still-target sim rig, polling."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import uvicorn
from fastapi.testclient import TestClient
from service_support import make_settings as make_settings

from app.config import Settings
from app.service.acquisition import Backoff
from app.service.sources import SimRig, sim_rig
from drivers.sim.scene import Scene

FAST_BACKOFF = Backoff(initial_s=0.02, max_s=0.1, fail_after=3, open_timeout_s=20.0,
                       read_timeout_s=5.0)
"""Retries in tens of milliseconds so fault tests finish quickly (policy, not timing)."""


def static_rig(settings: Settings, firmware: Any,
               target_xy_mm: tuple[float, float] | None = (470.0, 500.0)) -> SimRig:
    """Both emulated chips over one scene with a still target (or none)."""
    return sim_rig(settings, firmware, scene=Scene.paper_rig(target_xy_mm=target_xy_mm))


def sim_app(tmp_path: Any, firmware: Any,
            target_xy_mm: tuple[float, float] | None = (470.0, 500.0), **settings: Any) -> Any:
    """The service on the still-target (or empty) simulated rig, state in ``tmp_path``."""
    from app.web.main import create_app

    config = make_settings(tmp_path, **settings)
    rig = static_rig(config, firmware, target_xy_mm=target_xy_mm)
    return create_app(config, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)


def wait_for(client: TestClient, predicate: Callable[[Any], bool], path: str = "/api/health",
             timeout_s: float = 15.0) -> Any:
    """Poll ``path`` until ``predicate(json)`` holds; fail with the last body otherwise."""
    deadline = time.monotonic() + timeout_s
    body: Any = None
    while time.monotonic() < deadline:
        body = client.get(path).json()
        try:
            if predicate(body):
                return body
        except (KeyError, TypeError):  # e.g. a 503 "no snapshot yet" body
            pass
        time.sleep(0.05)
    raise AssertionError(f"{path} never satisfied the condition; last body: {body}")


def both_ok(body: Any) -> bool:
    return all(s["state"] == "ok" and s["frames"] >= 2 for s in body["sensors"].values())




@contextlib.contextmanager
def live_server(app: Any, sndbuf: int | None = None) -> Iterator[str]:
    """Serve ``app`` with uvicorn on 127.0.0.1 (ephemeral port) in a thread; yields its URL.

    ``sndbuf`` sets SO_SNDBUF on the listening socket (accepted sockets inherit it), so
    a client that stops reading backs up quickly instead of into megabytes of kernel buffer.
    """
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_config=None,
                                           lifespan="on"))
    listener = socket.socket()
    if sndbuf is not None:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, sndbuf)
    listener.bind(("127.0.0.1", 0))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [listener]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    assert server.started, "uvicorn did not start"
    try:
        yield f"http://127.0.0.1:{listener.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(timeout=15)
        listener.close()
