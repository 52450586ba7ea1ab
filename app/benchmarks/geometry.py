"""Cost of the zone geometry every estimator and the simulator lean on."""

from __future__ import annotations

import numpy as np

from app.benchmarks.framework import BenchOptions, Figures, benchmark, time_call
from tracking.geometry import Rig, zone_points_mm


@benchmark("geometry")
def zone_points(options: BenchOptions) -> Figures:
    """Zone hit points for one 8x8 frame (the 3D scene and dashboard do this per frame)."""
    pose = Rig.paper(resolution=64).sensor("left")
    distance = np.full(64, 500.0)
    repeats = 50 if options.quick else 2000
    return {"zone_points_8x8": time_call(lambda: zone_points_mm(pose, 64, distance),
                                         repeats=repeats)}
