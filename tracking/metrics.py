"""The paper's precision and accuracy tables, plus the error figures we report beside them.

The paper (Tables 3 and 4) groups estimates by target position and gives, per position and
axis, the *population* standard deviation of the trials (precision) and the mean over trials
of ``|value - actual| / actual`` in percent (accuracy), each with the average of its eight
cells. We add the Euclidean error's mean, RMSE and 95th percentile, which do not depend on
where the origin is (the percent error does: the same 10 mm is 3 % at 330 mm, 1.5 % at 660).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Estimate:
    """One scored estimate: the truth label and position, and the estimate (None: no target);
    optionally its time, sigma and flags (``evaluate --write-estimates``)."""

    label: str
    truth_x_mm: float
    truth_y_mm: float
    x_mm: float | None
    y_mm: float | None
    t_s: float | None = None
    sigma_mm: float | None = None
    flags: tuple[str, ...] = ()


@dataclass(frozen=True)
class PositionStats:
    """Table 3/4 cells and error figures for one labelled position."""

    label: str
    truth_mm: tuple[float, float]
    n: int
    n_total: int
    mean_mm: tuple[float, float] | None
    std_mm: tuple[float, float] | None
    mape_pct: tuple[float, float] | None
    mean_error_mm: float | None
    rmse_mm: float | None
    p95_error_mm: float | None

    def to_dict(self) -> dict[str, object]:
        """The ``positions[]`` entry of ``evaluate --json`` (contracts.md)."""
        return {
            "label": self.label, "truth_mm": list(self.truth_mm), "n": self.n,
            "n_total": self.n_total,
            "mean_mm": _r(self.mean_mm), "std_mm": _r(self.std_mm),
            "mape_pct": _r(self.mape_pct), "mean_error_mm": _r(self.mean_error_mm),
            "rmse_mm": _r(self.rmse_mm), "p95_error_mm": _r(self.p95_error_mm),
        }


@dataclass(frozen=True)
class Summary:
    """All positions plus the averages printed in the paper's last column."""

    positions: tuple[PositionStats, ...]
    std_avg_mm: float | None
    mape_avg_pct: float | None
    mean_error_mm: float | None
    rmse_mm: float | None
    p95_error_mm: float | None
    valid_fraction: float

    def to_dict(self) -> dict[str, object]:
        """``positions`` and ``overall`` of ``evaluate --json``."""
        return {
            "positions": [p.to_dict() for p in self.positions],
            "overall": {
                "std_avg_mm": _r(self.std_avg_mm), "mape_avg_pct": _r(self.mape_avg_pct),
                "mean_error_mm": _r(self.mean_error_mm), "rmse_mm": _r(self.rmse_mm),
                "p95_error_mm": _r(self.p95_error_mm),
                "valid_fraction": round(self.valid_fraction, 4),
            },
        }


def _r(value: object, ndigits: int = 2) -> object:
    if value is None:
        return None
    if isinstance(value, tuple):
        return [round(float(v), ndigits) for v in value]
    return round(float(value), ndigits)  # type: ignore[arg-type]


def population_std(values: Sequence[float] | NDArray[np.float64]) -> float:
    """Standard deviation with divisor n (the paper's Table 3), not n - 1."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.size == 0:
        raise ValueError("population_std needs at least one value")
    return float(np.sqrt(np.mean((arr - arr.mean()) ** 2)))


def mean_abs_pct_error(values: Sequence[float] | NDArray[np.float64], actual: float) -> float:
    """Mean over trials of ``|value - actual| / actual`` in percent (the paper's Table 4)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.size == 0:
        raise ValueError("mean_abs_pct_error needs at least one value")
    if actual == 0:
        raise ValueError("percent error is undefined for an actual position of 0 mm")
    return float(np.mean(np.abs(arr - actual)) / abs(actual) * 100.0)


def euclidean_errors_mm(estimates: Iterable[Estimate]) -> NDArray[np.float64]:
    """Distance from truth of every valid estimate, shape (n,)."""
    errs = [np.hypot(e.x_mm - e.truth_x_mm, e.y_mm - e.truth_y_mm)
            for e in estimates if e.x_mm is not None and e.y_mm is not None]
    return np.asarray(errs, dtype=np.float64)


def sigma_coverage(estimates: Iterable[Estimate], k: float = 2.0) -> float | None:
    """Share of the estimates with a position and a sigma whose Euclidean error is at most
    ``k`` sigma (issue 13: at least 0.9 at ``k = 2``); None when none has a sigma."""
    hits = [np.hypot(e.x_mm - e.truth_x_mm, e.y_mm - e.truth_y_mm) <= k * e.sigma_mm
            for e in estimates if e.x_mm is not None and e.y_mm is not None
            and e.sigma_mm is not None and np.isfinite(e.sigma_mm)]
    return float(np.mean(hits)) if hits else None


def _error_figures(errors: NDArray[np.float64]) -> tuple[float | None, float | None,
                                                          float | None]:
    if errors.size == 0:
        return None, None, None
    return (float(errors.mean()), float(np.sqrt(np.mean(errors**2))),
            float(np.percentile(errors, 95)))


def position_stats(label: str, estimates: Sequence[Estimate]) -> PositionStats:
    """Table 3 and 4 cells for one position's estimates (all with the same truth)."""
    if not estimates:
        raise ValueError(f"position {label!r} has no estimates")
    truth = (float(estimates[0].truth_x_mm), float(estimates[0].truth_y_mm))
    valid = [e for e in estimates if e.x_mm is not None and e.y_mm is not None]
    xs = np.array([e.x_mm for e in valid], dtype=np.float64)
    ys = np.array([e.y_mm for e in valid], dtype=np.float64)
    mean_err, rmse, p95 = _error_figures(euclidean_errors_mm(valid))
    if not valid:
        return PositionStats(label, truth, 0, len(estimates), None, None, None, None, None,
                             None)
    return PositionStats(
        label=label, truth_mm=truth, n=len(valid), n_total=len(estimates),
        mean_mm=(float(xs.mean()), float(ys.mean())),
        std_mm=(population_std(xs), population_std(ys)),
        mape_pct=(mean_abs_pct_error(xs, truth[0]), mean_abs_pct_error(ys, truth[1])),
        mean_error_mm=mean_err, rmse_mm=rmse, p95_error_mm=p95,
    )


def summarize(estimates: Sequence[Estimate]) -> Summary:
    """Group by label (first-seen order) and compute every table and figure.

    ``valid_fraction`` is the share of estimates that gave a position; the averages are the
    mean of the per-position, per-axis cells, as in the paper's "Average" column.
    """
    groups: dict[str, list[Estimate]] = {}
    for est in estimates:
        groups.setdefault(est.label, []).append(est)
    positions = tuple(position_stats(label, group) for label, group in groups.items())
    stds = [v for p in positions if p.std_mm is not None for v in p.std_mm]
    mapes = [v for p in positions if p.mape_pct is not None for v in p.mape_pct]
    mean_err, rmse, p95 = _error_figures(euclidean_errors_mm(estimates))
    total = len(estimates)
    n_valid = sum(1 for e in estimates if e.x_mm is not None and e.y_mm is not None)
    return Summary(
        positions=positions,
        std_avg_mm=float(np.mean(stds)) if stds else None,
        mape_avg_pct=float(np.mean(mapes)) if mapes else None,
        mean_error_mm=mean_err, rmse_mm=rmse, p95_error_mm=p95,
        valid_fraction=n_valid / total if total else 0.0,
    )
