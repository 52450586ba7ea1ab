"""Cost of the estimators and the full pipeline per frame pair (issue 8: best <= 200 us at 8x8).

Frames come from the simulator (noise on), rendered once before timing; each call runs the
pipeline on the next pair of a 2 s sequence, as the live service would. ``best_pipeline``
uses a captured background; ``best_pipeline_online`` learns it online from every frame, as
the service does until one is captured.
"""

from __future__ import annotations

import itertools

from app.benchmarks.framework import BenchOptions, Figures, benchmark, time_call
from drivers.sim.scene import Scene
from tracking.best import BestEstimator
from tracking.frames import ZoneFrame
from tracking.geometry import Rig
from tracking.pipeline import Pipeline


def _pairs(resolution: int, n: int = 30) -> tuple[Rig, list[dict[str, ZoneFrame | None]],
                                                     list[dict[str, ZoneFrame | None]]]:
    target = Scene.paper_rig((500.0, 450.0), lighting="room", seed=3)
    empty = Scene.paper_rig(None, lighting="room", seed=4)
    rig = Rig.paper(resolution=resolution)
    ids = ("left", "right")
    pairs: list[dict[str, ZoneFrame | None]] = [
        {s: target.measure(s, resolution, k / 15.0) for s in ids} for k in range(n)]
    bg: list[dict[str, ZoneFrame | None]] = [
        {s: empty.measure(s, resolution, k / 15.0) for s in ids} for k in range(15)]
    return rig, pairs, bg


@benchmark("tracking")
def estimators(options: BenchOptions) -> Figures:
    """paper, best alone, and the best pipeline (captured / online background) per frame pair."""
    repeats = 30 if options.quick else 500
    out: Figures = {}
    for resolution, grid in ((16, "4x4"), (64, "8x8")):
        rig, pairs, bg = _pairs(resolution)
        for name in ("paper", "best"):
            pipe = Pipeline(rig, estimator=name)
            pipe.capture_background(bg)
            cycle = itertools.cycle(enumerate(pairs))

            def step(pipe: Pipeline = pipe, cycle: itertools.cycle = cycle) -> None:
                k, frames = next(cycle)
                pipe.process(frames, k / 15.0)

            key = "paper" if name == "paper" else "best_pipeline"
            out[f"{key}_{grid}"] = time_call(step, repeats=repeats)
        est = BestEstimator(rig)
        learned = Pipeline(rig)
        learned.capture_background(bg)
        cycle2 = itertools.cycle(pairs)

        def estimate(est: BestEstimator = est, pipe: Pipeline = learned,
                     cycle2: itertools.cycle = cycle2) -> None:
            est.estimate(next(cycle2), 0.0, pipe.background)

        out[f"best_estimator_{grid}"] = time_call(estimate, repeats=repeats)
        # The service before a background is captured: the pipeline also learns it online
        # from every frame (warmed up on the empty scene so that the sensors count as
        # learned).
        online = Pipeline(rig)
        for k, frames in enumerate(bg * 3):
            online.process(frames, k / 15.0)
        clock = itertools.count(45)
        cycle3 = itertools.cycle(pairs)

        def learn(pipe: Pipeline = online, cycle3: itertools.cycle = cycle3,
                  clock: itertools.count = clock) -> None:
            pipe.process(next(cycle3), next(clock) / 15.0)

        out[f"best_pipeline_online_{grid}"] = time_call(learn, repeats=repeats)
    return out
