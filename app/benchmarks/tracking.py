"""Cost of the estimators and the full pipeline per frame pair (issue 8: best <= 200 us at 8x8).

Frames come from the simulator (noise on), rendered once before timing; each call runs the
pipeline on the next pair of a 2 s sequence, as the live service would. ``best_pipeline``
uses a captured background; ``best_pipeline_online`` learns it online from every frame, as
the service does until one is captured.
"""

from __future__ import annotations

import itertools
import time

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


def _recording_steps(seed: int, resolution: int, seconds: float | None
                     ) -> tuple[Rig, list[tuple[float, dict[str, ZoneFrame | None]]]]:
    """A whole ``paper-dark`` recording of the seeded randomised rig, as frame pairs (the
    simulator's cost is paid here, before any timing)."""
    from app.commands.evaluate import paired_steps
    from drivers.sim.scenarios import make_scenario

    scen = make_scenario("paper-dark", seed=seed, resolution=resolution, rig="random",
                         rig_seed=seed)
    rig = scen.nominal_rig()
    ids = tuple(p.id for p in rig.sensors)
    steps = [(s.t_s, s.frames) for s in paired_steps(scen.items(seconds), ids)]
    return rig, steps


@benchmark("tracking_recordings")
def recordings(options: BenchOptions) -> Figures:
    """Whole deviated recordings: best (learning the rig) against paper per frame pair.

    Issue 13 asks for ``best`` at most 10 times ``paper`` per frame pair over whole
    recordings: the cached case of ``tracking`` hides what a recording of a randomised
    rig costs (cold fits, new zone patterns, the rig learner's work). Each estimator runs
    once over the same frames; the figure is the mean over every frame pair.
    """
    from tracking import paper

    seeds = (1,) if options.quick else (1, 2, 3)
    seconds = 20.0 if options.quick else None
    out: Figures = {}
    for resolution, grid in ((64, "8x8"), (16, "4x4")):
        totals = {"paper": 0.0, "paper-program": 0.0, "best": 0.0}
        pairs = 0
        for seed in seeds:
            rig, steps = _recording_steps(seed, resolution, seconds)
            pairs += len(steps)
            start = time.perf_counter()
            for t_s, frames in steps:
                paper.estimate(rig, frames, t_s)
            totals["paper"] += time.perf_counter() - start
            for name in ("paper-program", "best"):
                pipe = Pipeline(rig, estimator=name)
                start = time.perf_counter()
                for t_s, frames in steps:
                    pipe.process(frames, t_s)
                totals[name] += time.perf_counter() - start
        per = {k: v / max(pairs, 1) * 1e6 for k, v in totals.items()}
        out[f"randomised_paper_dark_{grid}"] = {
            "seeds": list(seeds), "frame_pairs": pairs,
            **{f"{k.replace('-', '_')}_us_per_pair": round(v, 1) for k, v in per.items()},
            "best_over_paper": round(per["best"] / per["paper"], 2)}
    return out
