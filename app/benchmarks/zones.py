"""Cost of the zones per frame pair: linker, membership, state machines (issue 15).

The zone runtime runs on the event loop once per published position, so its cost adds to
every frame's latency. Positions follow a random walk through the frame with the ``best``
estimator's typical sigma; zones are hexagons spread over the frame, a quarter of them
exclusion and entry zones.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from app.benchmarks.framework import BenchOptions, Figures, benchmark, time_call
from app.zones.config import ZoneConfig
from app.zones.runtime import ZoneRuntime
from tracking.result import TrackResult


def _zones(n: int) -> list[ZoneConfig]:
    rng = np.random.default_rng(n)
    kinds = ["presence", "presence", "presence", "exclusion", "presence", "entry",
             "presence", "presence"]
    out = []
    for k in range(n):
        cx, cy = rng.uniform(150, 800, 2)
        r = rng.uniform(80, 200)
        pts = [(float(cx + r * math.cos(a)), float(cy + r * math.sin(a)))
               for a in np.linspace(0, 2 * math.pi, 7)[:-1]]
        out.append(ZoneConfig(id=f"z{k}", kind=kinds[k % len(kinds)],
                              points_mm=pts))
    return out


def _results(n: int = 600) -> list[TrackResult]:
    rng = np.random.default_rng(7)
    xy = np.cumsum(rng.normal(0, 15, (n, 2)), axis=0) % 900 + 30
    return [TrackResult(t_s=k / 60, estimator="best", valid=True, x_mm=float(x),
                        y_mm=float(y), sigma_mm=float(rng.uniform(3, 15)))
            for k, (x, y) in enumerate(xy)]


@benchmark("zones")
def evaluate(options: BenchOptions) -> Figures:
    """ZoneRuntime.evaluate per frame pair with 1, 8 and 32 zones (one track)."""
    repeats = 60 if options.quick else 2000
    results = _results()
    out: Figures = {}
    for n in (0, 1, 8, 32):
        runtime = ZoneRuntime(_zones(n))
        frames = itertools.cycle(enumerate(results))
        clock = itertools.count()

        def step(runtime: ZoneRuntime = runtime, frames: itertools.cycle = frames,
                 clock: itertools.count = clock) -> None:
            _, result = next(frames)
            runtime.evaluate(result, 1.8e9 + next(clock) / 60.0)

        out[f"evaluate_{n}_zones"] = time_call(step, repeats=repeats)
    return out
