"""The paper's Tables 1 and 2 as per-spot statistics, and how far a simulation is from them.

Spots are keyed by their true position, not by label: the room-light table (exp1) prints
P3 as (330, 660) and P4 as (660, 660), while its estimates cluster near (660, 660) and
(230, 770). :func:`paper_spots` takes ``swap_exp1`` to test both readings of that table.
The comparison uses what the paper reports: per-spot means and population standard
deviations per axis, and the program's estimates only.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Position = tuple[float, float]
EXPERIMENTS = {"exp1": "room", "exp2": "dark"}
"""The paper's experiments and their lighting (Table 1: room light, Table 2: dark)."""
STD_FLOOR_MM = 1.0
"""Population std below this counts as this in ratios (a spot that never moved)."""


@dataclass(frozen=True)
class SpotStats:
    """Per-spot statistics of estimates: mean and population std per axis, valid share."""

    truth: Position
    n: int
    mean: tuple[float, float]
    std: tuple[float, float]
    valid: float

    @classmethod
    def typical(cls, truth: Position, xy: FloatArray, trials: int = 10) -> SpotStats:
        """What a table of ``trials`` estimates typically shows: the statistics of each
        consecutive group of that many, and their median (mean and std per axis).

        The paper printed ten trials per spot; a rare outlier (one frame in a few hundred)
        rarely lands in ten, but in a long simulation it always does and would dominate a
        plain standard deviation.
        """
        groups = [cls.of(truth, xy[k:k + trials])
                  for k in range(0, xy.shape[0] - trials + 1, trials)]
        groups = [g for g in groups if g.n >= 2]
        if not groups:
            return cls.of(truth, xy)
        mean = np.median([g.mean for g in groups], axis=0)
        std = np.median([g.std for g in groups], axis=0)
        valid = float(np.all(np.isfinite(xy), axis=-1).mean())
        return cls(truth, sum(g.n for g in groups), (float(mean[0]), float(mean[1])),
                   (float(std[0]), float(std[1])), valid)

    @classmethod
    def of(cls, truth: Position, xy: FloatArray) -> SpotStats:
        ok = np.all(np.isfinite(xy), axis=-1)
        good = xy[ok]
        if good.shape[0] == 0:
            return cls(truth, 0, (math.nan, math.nan), (math.nan, math.nan), 0.0)
        mean, std = good.mean(axis=0), good.std(axis=0)
        return cls(truth, int(good.shape[0]), (float(mean[0]), float(mean[1])),
                   (float(std[0]), float(std[1])), float(ok.mean()))


def paper_samples(path: Path, experiment: str, swap_exp1: bool = True
                  ) -> dict[Position, tuple[str, FloatArray]]:
    """The table's estimates of one experiment: true position -> (printed label, (n, 2)).

    ``swap_exp1`` exchanges exp1's printed P3 and P4 positions (the labels look swapped).
    """
    with path.open(newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r["experiment"] == experiment]
    if not rows:
        raise ValueError(f"{path}: no rows of experiment {experiment!r}")
    groups: dict[str, list[dict[str, str]]] = {}
    for row in rows:
        groups.setdefault(row["label"], []).append(row)
    truths = {label: (float(g[0]["truth_x_mm"]), float(g[0]["truth_y_mm"]))
              for label, g in groups.items()}
    if swap_exp1 and experiment == "exp1":
        truths["P3"], truths["P4"] = truths["P4"], truths["P3"]
    return {truths[label]: (label, np.array([[float(r["x_mm"]), float(r["y_mm"])]
                                              for r in group]))
            for label, group in groups.items()}


def paper_spots(path: Path, experiment: str, swap_exp1: bool = True
                ) -> dict[Position, tuple[str, SpotStats]]:
    """The table's spots of one experiment: true position -> (printed label, statistics)."""
    return {truth: (label, SpotStats.of(truth, xy))
            for truth, (label, xy) in paper_samples(path, experiment, swap_exp1).items()}


@dataclass(frozen=True)
class SpotResidual:
    """Simulation against table at one spot: mean offset (sim - table), std ratios."""

    truth: Position
    label: str
    d_mean: tuple[float, float]
    std_ratio: tuple[float, float]
    sim: SpotStats
    table: SpotStats

    @property
    def mean_error_mm(self) -> float:
        """Distance between the two means (inf if the simulation never gave a position)."""
        error = math.hypot(*self.d_mean)
        return error if math.isfinite(error) else math.inf

    @property
    def std_factor(self) -> float:
        """The worse axis' ratio as a factor >= 1 (1.5 means 1.5 times off either way)."""
        return max(max(r, 1.0 / r) if r > 0 else math.inf for r in self.std_ratio)


@dataclass(frozen=True)
class Comparison:
    """All spots of one experiment."""

    experiment: str
    spots: tuple[SpotResidual, ...]

    @property
    def worst_mean_mm(self) -> float:
        return max(s.mean_error_mm for s in self.spots)

    @property
    def rms_mean_mm(self) -> float:
        return math.sqrt(sum(s.mean_error_mm**2 for s in self.spots) / len(self.spots))

    @property
    def worst_std_factor(self) -> float:
        return max(s.std_factor for s in self.spots)

    @property
    def std_avg_ratio(self) -> float:
        """Mean of the simulated per-axis stds over the table's (Table 3's 'Average')."""
        sim = np.mean([s.sim.std for s in self.spots])
        table = np.mean([s.table.std for s in self.spots])
        return float(sim / table)


def compare(experiment: str, sim: Mapping[Position, SpotStats],
            table: Mapping[Position, tuple[str, SpotStats]]) -> Comparison:
    """Residuals of simulated statistics against the table's, spot by spot."""
    out = []
    for truth, (label, tab) in table.items():
        got = sim[truth]
        ratio = tuple(max(g, STD_FLOOR_MM) / max(t, STD_FLOOR_MM) if math.isfinite(g) else 0.0
                      for g, t in zip(got.std, tab.std, strict=True))
        out.append(SpotResidual(truth, label, (got.mean[0] - tab.mean[0],
                                               got.mean[1] - tab.mean[1]),
                                (ratio[0], ratio[1]), got, tab))
    return Comparison(experiment, tuple(out))
