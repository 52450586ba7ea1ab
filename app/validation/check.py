"""The simulator's defaults against the paper's tables, with nothing borrowed from the fit.

``paper-dark`` and ``paper-room`` are simulated as ``tof-tracker simulate`` writes them
(default physics, the paper's rig), frames are paired as ``evaluate`` pairs them, and the
real ``paper-program`` estimator runs in the real pipeline. Per-spot statistics are those
of ten consecutive estimates, the median over all such groups and seeds
(:meth:`~app.validation.tables.SpotStats.typical`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.commands.evaluate import paired_steps
from app.validation.tables import Comparison, Position, SpotStats, compare
from drivers.sim.scenarios import make_scenario
from tracking.pipeline import Pipeline

SCENARIO_OF = {"exp2": "paper-dark", "exp1": "paper-room"}


def scenario_positions(scenario: str, seeds: Sequence[int], resolution: int = 16,
                       estimator: str = "paper-program") -> dict[Position, np.ndarray]:
    """The estimator's (x, y) per true spot over the seeds (NaN where it gave none)."""
    out: dict[Position, list[tuple[float, float]]] = {}
    for seed in seeds:
        scen = make_scenario(scenario, seed=seed, resolution=resolution)
        pipe = Pipeline(scen.nominal_rig(), estimator=estimator)
        for step in paired_steps(scen.items(), scen.scene.sensor_ids):
            result = pipe.process(step.frames, step.t_s)
            truth = step.truth
            if truth is None or truth.x_mm is None or truth.y_mm is None:
                continue
            xy = (result.x_mm, result.y_mm) if result.valid else (np.nan, np.nan)
            out.setdefault((truth.x_mm, truth.y_mm), []).append(
                (float(xy[0]), float(xy[1])))  # type: ignore[arg-type]
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def percent_error(truth: Position, xy: np.ndarray, trials: int = 10) -> float:
    """Table 4's cell average for one spot: mean |value - actual| / actual over x and y, in
    percent, the median over groups of ``trials`` estimates (as :meth:`SpotStats.typical`)."""
    t = np.asarray(truth, dtype=np.float64)
    ok = xy[np.all(np.isfinite(xy), axis=1)]
    groups = [ok[k:k + trials] for k in range(0, max(len(ok) - trials + 1, 1), trials)]
    return float(np.median([100.0 * np.mean(np.abs(g - t) / t) for g in groups if len(g)]))


def check_defaults(tables: dict[str, dict[Position, tuple[str, SpotStats]]],
                   seeds: Sequence[int], resolution: int = 16
                   ) -> tuple[dict[str, Comparison], dict[str, float]]:
    """Stage 5: each experiment's scenario at the defaults against its table, and each
    simulated experiment's Table 4 average percent error."""
    out, errors = {}, {}
    for experiment, table in tables.items():
        positions = scenario_positions(SCENARIO_OF[experiment], seeds, resolution)
        stats = {xy: SpotStats.typical(xy, positions[xy]) for xy in table}
        out[experiment] = compare(experiment, stats, table)
        errors[experiment] = float(np.mean([percent_error(xy, positions[xy]) for xy in table]))
    return out, errors

