"""Shared by the zone and history service tests: the sim service with zones configured."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).resolve().parent / "app"))
from svc_helpers import FAST_BACKOFF, both_ok, make_settings, wait_for

from app.service.sources import sim_rig
from app.web.main import create_app
from drivers.firmware import load_firmware
from drivers.sim.motion import Trajectory
from drivers.sim.scene import Scene, SimTarget

MIDDLE = [[370, 400], [570, 400], [570, 600], [370, 600]]
"""A 200 mm square around the simulated target's spot (470, 500)."""
CORNER = [[750, 100], [900, 100], [900, 250], [750, 250]]
"""A square the target never visits."""


def zone(zid: str, points: list[list[float]], kind: str = "presence", **extra: Any
         ) -> dict[str, Any]:
    return {"id": zid, "name": zid.title(), "kind": kind, "points_mm": points, **extra}


@pytest.fixture(scope="session")
def firmware() -> Any:
    return load_firmware(None, None)


class MovableTarget(Trajectory):
    """A target the test puts down and takes away (``xy``; None: absent), so a visit starts
    when the test says, however long the service took to start."""

    def __init__(self) -> None:
        self.xy: tuple[float, float] | None = None

    def at(self, t_s: float) -> tuple[str | None, float, float] | None:
        xy = self.xy
        return None if xy is None else (None, xy[0], xy[1])


def movable_scene() -> tuple[Scene, MovableTarget]:
    """The paper's rig (ideal physics) with a :class:`MovableTarget`, rendered in the test's
    process."""
    target = MovableTarget()
    return Scene.paper_rig(targets=[SimTarget(target)], physics="ideal"), target


@contextmanager
def zone_service(tmp_path: Path, firmware: Any, *, scene: Scene | None = None,
                 prepare: Callable[[Any], None] | None = None,
                 **settings: Any) -> Iterator[TestClient]:
    """The service on the sim rig (a still target at (470, 500) unless ``scene``), both
    sensors delivering; ``prepare(service)`` runs before it starts. The simulator's ideal
    physics: these tests are about the zones and history, not the tracking's accuracy
    (tests/zones/test_zones_walk.py runs the default, fitted one)."""
    cfg = make_settings(tmp_path, **settings)
    rig = sim_rig(cfg, firmware, scene=scene or Scene.paper_rig(target_xy_mm=(470.0, 500.0),
                                                                physics="ideal"))
    app = create_app(cfg, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)
    if prepare is not None:
        prepare(app.state.service)
    with TestClient(app) as client:
        wait_for(client, both_ok)
        yield client


def zone_state(client: TestClient, zid: str) -> dict[str, Any]:
    return next(z for z in client.get("/api/zones").json()["zones"] if z["id"] == zid)


def wait_zone(client: TestClient, zid: str, state: str, timeout_s: float = 15.0
              ) -> dict[str, Any]:
    body = wait_for(client, lambda b: any(z["id"] == zid and z["state"] == state
                                          for z in b["zones"]), "/api/zones", timeout_s)
    return next(z for z in body["zones"] if z["id"] == zid)
