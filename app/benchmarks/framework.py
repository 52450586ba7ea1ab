"""Benchmark framework behind ``tof-tracker bench --json``.

Benchmarks live in ``app/benchmarks/<area>.py`` as functions decorated with
:func:`benchmark`. Each returns a dict of named figures; :func:`time_call` measures a
callable with warm-up and repeats and reports median and p95. Benchmarks are not tests:
no timing assertions anywhere in pytest.
"""

from __future__ import annotations

import importlib
import pkgutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

Figures = dict[str, Any]


@dataclass(frozen=True)
class BenchOptions:
    """Knobs every benchmark receives: ``quick`` trims repeats, ``seconds`` sets soak length."""

    quick: bool = False
    seconds: float | None = None


@dataclass(frozen=True)
class Benchmark:
    name: str
    func: Callable[[BenchOptions], Figures]
    doc: str


_REGISTRY: dict[str, Benchmark] = {}


def benchmark(name: str) -> Callable[[Callable[[BenchOptions], Figures]],
                                     Callable[[BenchOptions], Figures]]:
    """Register a benchmark under ``name`` (its figures appear under that key)."""

    def wrap(func: Callable[[BenchOptions], Figures]) -> Callable[[BenchOptions], Figures]:
        if name in _REGISTRY:
            raise ValueError(f"benchmark {name!r} registered twice")
        _REGISTRY[name] = Benchmark(name, func, (func.__doc__ or "").strip().splitlines()[0]
                                    if func.__doc__ else "")
        return func

    return wrap


def registry() -> dict[str, Benchmark]:
    """All benchmarks, importing every module in ``app.benchmarks`` once."""
    from app import benchmarks

    for info in pkgutil.iter_modules(benchmarks.__path__):
        importlib.import_module(f"{benchmarks.__name__}.{info.name}")
    return dict(sorted(_REGISTRY.items()))


def time_call(func: Callable[[], object], *, repeats: int = 200, warmup: int = 20,
              unit: str = "us") -> Figures:
    """Median and p95 wall time of ``func()`` after ``warmup`` unmeasured calls."""
    scale = {"us": 1e6, "ms": 1e3, "s": 1.0}[unit]
    for _ in range(warmup):
        func()
    samples = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter()
        func()
        samples[i] = time.perf_counter() - start
    return {
        f"median_{unit}": round(float(np.median(samples)) * scale, 3),
        f"p95_{unit}": round(float(np.percentile(samples, 95)) * scale, 3),
        "repeats": repeats,
        "warmup": warmup,
    }


def run(names: list[str] | None = None, options: BenchOptions | None = None,
        on_start: Callable[[int, int, str], None] | None = None) -> Figures:
    """Run the chosen benchmarks (all by default) and gather their figures.

    ``on_start(index, count, name)`` is called before each one (the CLI's progress bar).
    """
    options = options or BenchOptions()
    known = registry()
    chosen = names or list(known)
    unknown = [n for n in chosen if n not in known]
    if unknown:
        raise KeyError(f"unknown benchmark {unknown[0]!r}; known: {', '.join(known)}")
    out: Figures = {}
    for index, name in enumerate(chosen):
        if on_start is not None:
            on_start(index, len(chosen), name)
        out[name] = known[name].func(options)
    return out
