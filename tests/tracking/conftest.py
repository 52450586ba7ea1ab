"""Helpers for the tracking tests: frames from the simulator (the truth) and by hand."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from drivers.sim.scene import Scene
from tracking.background import BackgroundModel
from tracking.frames import TargetStatus, ZoneFrame

SENSORS = ("left", "right")


def hand_frame(sensor_id: str, distances: dict[int, float], resolution: int = 16,
               status: int = int(TargetStatus.VALID)) -> ZoneFrame:
    """A frame where only the given zones detected a target (others: nothing, 255)."""
    dist = np.zeros(resolution)
    st = np.full(resolution, int(TargetStatus.NO_TARGET))
    nb = np.zeros(resolution)
    for k, d in distances.items():
        dist[k], st[k], nb[k] = d, status, 1
    return ZoneFrame(sensor_id, 0.0, 0, dist, st, nb)


def sim_pair(xy: tuple[float, float] | None, resolution: int, t_s: float = 0.0, *,
             noise: bool = False, lighting: str = "dark", seed: int = 0
             ) -> dict[str, ZoneFrame | None]:
    """Both sensors' frames of the paper's rig with the target at ``xy`` (None: empty), in
    the ideal physics the ``best`` estimator's forward model assumes."""
    scene = Scene.paper_rig(xy, lighting=lighting, seed=seed, noise=noise,  # type: ignore[arg-type]
                            physics="ideal")
    return {s: scene.measure(s, resolution, t_s) for s in SENSORS}


def captured_background(resolution: int, frames: int = 1, *, noise: bool = False,
                        lighting: str = "dark") -> BackgroundModel:
    """A background model captured from the empty paper rig."""
    model = BackgroundModel()
    model.capture([sim_pair(None, resolution, k / 15.0, noise=noise, lighting=lighting,
                            seed=k) for k in range(frames)])
    return model


@pytest.fixture(scope="session")
def backgrounds() -> dict[int, BackgroundModel]:
    """Noise-free empty-scene backgrounds at 4x4 and 8x8."""
    return {res: captured_background(res) for res in (16, 64)}


def grid(xs: Sequence[float], ys: Sequence[float]) -> list[tuple[float, float]]:
    return [(float(x), float(y)) for x in xs for y in ys]
