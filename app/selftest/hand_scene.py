"""For ``selftest --sim``: the simulated rig with a hand that can cover half of a sensor.

The hand is 150 mm in front of the sensor and covers the zones of one half as
:mod:`tracking.geometry` defines them, i.e. an emulated chip mounted as documented;
``mounting`` turns the sensor's zone grid (``"rotated_180"``, ``"mirrored_lr"``) to show
what the self-test reports for a wrongly mounted one.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from app.selftest.orientation import half_mask

HAND_MM = 150.0


class HandScene:
    """Wraps a scene; ``place(sensor, half)`` puts the hand there, ``place(sensor, None)``
    takes it away."""

    def __init__(self, scene: Any, mounting: dict[str, str] | None = None) -> None:
        self.scene = scene
        self.mounting = mounting or {}
        self.hand: dict[str, str] = {}

    def place(self, sensor_id: str, half: str | None) -> None:
        if half is None:
            self.hand.pop(sensor_id, None)
        else:
            self.hand[sensor_id] = half

    def measure(self, sensor_id: str, resolution: int, t_s: float, **kwargs: Any) -> Any:
        frame = self.scene.measure(sensor_id, resolution, t_s, **kwargs)
        half = self.hand.get(sensor_id)
        if half is None:
            return frame
        mask = half_mask(half, resolution)
        n = 4 if resolution == 16 else 8
        grid = mask.reshape(n, n)
        turn = self.mounting.get(sensor_id)
        if turn == "rotated_180":
            grid = grid[::-1, ::-1]
        elif turn == "mirrored_lr":
            grid = grid[:, ::-1]
        mask = grid.ravel()
        return dataclasses.replace(
            frame,
            distance_mm=np.where(mask, HAND_MM, frame.distance_mm),
            target_status=np.where(mask, 5, frame.target_status).astype(np.uint8),
            nb_target_detected=np.where(mask, 1, frame.nb_target_detected).astype(np.uint8))
