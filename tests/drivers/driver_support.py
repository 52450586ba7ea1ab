"""Helpers shared by the driver tests (a plain module: ``conftest`` is not importable)."""

from __future__ import annotations

from typing import Any

import numpy as np

from drivers.emulator import ManualClock
from drivers.sim.scene import Scene
from drivers.vl53l7cx import VL53L7CX


def expected_distance_mm(scene: Scene, sensor_id: str, resolution: int) -> np.ndarray:
    """What the chip must report: int16 quarter-mm encoding, negatives clamped (ULD)."""
    truth = scene.measure(sensor_id, resolution, 0.0).distance_mm
    return np.maximum(np.round(truth * 4.0) / 4.0, 0.0)


def next_frame(driver: VL53L7CX, clock: ManualClock, hz: int) -> Any:
    """Advance one frame period and read the frame."""
    clock.advance(1.0 / hz)
    driver.wait_for_frame()
    return driver.get_ranging_data()
