"""The fit of the simulator's free physics to the paper's Tables 1 and 2, stage by stage.

Every stage simulates the paper's program (``paper-program``) at the four spots and
compares per-spot means and population standard deviations with the tables
(:mod:`app.validation.tables`); renderings are reused across continuous parameters
(:mod:`app.validation.runs`). The stages, each reported with its residuals:

1. :func:`orientation_sweep`: distance convention x sensor orientation (roll and zone order,
   the same on both sensors: identical brackets), noise-free, range excess fitted.
2. :func:`dark_fit`: for each convention at its best orientation, nested models on the dark
   table (exp2): excess only; + the two sensors' yaw errors; + a per-sensor offset
   difference; + the weak-return bias (or, instead, a range scale). Seed-averaged, with noise.
3. :func:`noise_fit`: the noise scale on exp2's standard deviations.
4. :func:`room_fit`: the room light's ambient rate and its effect on timing noise, on exp1's
   standard deviations only; exp1's means are then a prediction (held out), for both
   readings of its P3/P4 labels.
5. :func:`check_defaults`: the real simulator with its defaults (``paper-dark``,
   ``paper-room``), through the real pipeline, several seeds, against both tables.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from app.validation.runs import (
    SPOTS_MM,
    Continuous,
    FloatArray,
    SensorRun,
    World,
    program_positions,
    render,
)
from app.validation.tables import (
    Comparison,
    Position,
    SpotStats,
    compare,
    paper_samples,
    paper_spots,
)
from drivers.sim.physics import SIM_DISTANCE_MODELS, SimDistanceModel

ROLLS_DEG = (0.0, 45.0, -45.0, 90.0, -90.0, 135.0, -135.0, 180.0)
YAWS_DEG = (-6.0, -4.0, -2.0, 0.0, 2.0, 4.0, 6.0)
EXCESS_GRID_MM = tuple(float(e) for e in range(0, 121, 4))


@dataclass(frozen=True)
class Settings:
    """How much simulation each stage gets (``quick`` for tests and smoke runs)."""

    seeds: tuple[int, ...] = (1, 2, 3)
    frames_per_spot: int = 20
    yaws_deg: tuple[float, ...] = YAWS_DEG
    refine_top: int = 6

    @classmethod
    def quick(cls) -> Settings:
        return cls(seeds=(1,), frames_per_spot=10, yaws_deg=(-2.0, 0.0, 2.0), refine_top=2)


@dataclass(frozen=True)
class Tables:
    """Both experiments' spots (exp1 with its P3/P4 labels swapped, and as printed)."""

    dark: dict[Position, tuple[str, SpotStats]]
    room: dict[Position, tuple[str, SpotStats]]
    room_as_printed: dict[Position, tuple[str, SpotStats]]
    samples: dict[str, dict[Position, FloatArray]]
    """The estimates themselves per experiment (exp1 with P3/P4 swapped)."""

    @classmethod
    def load(cls, path: Path) -> Tables:
        samples = {e: {xy: v for xy, (_, v) in paper_samples(path, e).items()}
                   for e in ("exp1", "exp2")}
        return cls(paper_spots(path, "exp2"), paper_spots(path, "exp1"),
                   paper_spots(path, "exp1", swap_exp1=False), samples)


def spot_stats(positions: FloatArray) -> dict[Position, SpotStats]:
    """Typical ten-trial statistics per spot of the program's positions (spots, n, 2)."""
    return {xy: SpotStats.typical(xy, positions[i]) for i, xy in enumerate(SPOTS_MM)}


@dataclass(frozen=True)
class Fitted:
    """One hypothesis at its best continuous values, and its comparison with a table."""

    name: str
    world: World
    params: Continuous
    comparison: Comparison
    free: tuple[str, ...] = ()


# -- stage 1 ---------------------------------------------------------------------------


@dataclass(frozen=True)
class OrientationResult:
    convention: SimDistanceModel
    roll_deg: float
    mirrored: bool
    excess_mm: float
    comparison: Comparison


def orientation_sweep(tables: Tables) -> list[OrientationResult]:
    """Stage 1: every convention x orientation (both sensors alike), noise-free, yaw 0."""
    out: list[OrientationResult] = []
    for convention in SIM_DISTANCE_MODELS:
        for mirrored in (False, True):
            for roll in ROLLS_DEG:
                world = World(convention=convention, rolls_deg=(roll, roll),
                              mirrored=(mirrored, mirrored))
                one, two = (_noise_free(render(world, i, (0,), 1)) for i in (0, 1))
                fits = [(compare("exp2", spot_stats(program_positions(
                    one, two, Continuous(excess_mm=e))), tables.dark), e)
                    for e in EXCESS_GRID_MM]
                comparison, excess = min(fits, key=lambda f: f[0].rms_mean_mm)
                out.append(OrientationResult(convention, roll, mirrored, excess, comparison))
    out.sort(key=lambda r: r.comparison.rms_mean_mm)
    return out


def _noise_free(run: SensorRun) -> SensorRun:
    return SensorRun(run.plain, run.soaked, run.plain, run.sigma)


# -- stage 2 ---------------------------------------------------------------------------

MODELS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("excess", ("excess",)),
    ("+ yaws", ("excess", "yaws")),
    ("+ offset difference", ("excess", "yaws", "delta")),
    ("+ weak-return bias", ("excess", "yaws", "delta", "beta")),
    ("+ range scale (no bias)", ("excess", "yaws", "delta", "scale")),
)
"""Nested models of stage 2 (name, free parameters)."""


@dataclass
class Renderings:
    """Per-sensor renderings by yaw for one discrete world (built on demand)."""

    world: World
    settings: Settings
    cache: dict[tuple[int, float], SensorRun] = field(default_factory=dict)

    def run(self, index: int, yaw: float) -> SensorRun:
        key = (index, yaw)
        if key not in self.cache:
            yaws = list(self.world.yaws_deg)
            yaws[index] = yaw
            world = replace(self.world, yaws_deg=(yaws[0], yaws[1]))
            self.cache[key] = render(world, index, self.settings.seeds,
                                     self.settings.frames_per_spot)
        return self.cache[key]

    def compare(self, yaws: tuple[float, float], p: Continuous, experiment: str,
                table: dict[Position, tuple[str, SpotStats]]) -> Comparison:
        pos = program_positions(self.run(0, yaws[0]), self.run(1, yaws[1]), p)
        return compare(experiment, spot_stats(pos), table)


def _params(free: tuple[str, ...], v: Iterable[float]) -> Continuous:
    it = iter(v)
    excess = next(it) if "excess" in free else 0.0
    delta = next(it) if "delta" in free else 0.0
    beta = next(it) if "beta" in free else 0.0
    scale = next(it) if "scale" in free else 1.0
    return Continuous(excess_mm=excess, sigma_bias=beta, range_scale=scale,
                      offsets_mm=(-delta / 2.0, delta / 2.0))


def _start(free: tuple[str, ...]) -> tuple[list[float], list[float]]:
    x0, steps = [30.0], [15.0]
    if "delta" in free:
        x0.append(0.0)
        steps.append(15.0)
    if "beta" in free:
        x0.append(1.5)
        steps.append(1.5)
    if "scale" in free:
        x0.append(1.0)
        steps.append(0.02)
    return x0, steps


def _minimise(f: Callable[[Continuous], float], free: tuple[str, ...]) -> Continuous:
    """Nelder-Mead over the free continuous parameters from two starts (the objective
    steps at whole millimetres, so a gradient method would stall)."""
    x0, steps = _start(free)
    best = None
    for shift in (0.0, 25.0):
        start = np.array(x0, dtype=float)
        start[0] += shift
        simplex = np.vstack([start] + [start + np.eye(len(start))[i] * steps[i]
                                       for i in range(len(start))])
        result = minimize(lambda v: f(_params(free, v)), start, method="Nelder-Mead",
                          options={"initial_simplex": simplex, "xatol": 0.2, "fatol": 0.02,
                                   "maxiter": 400})
        if best is None or result.fun < best.fun:
            best = result
    assert best is not None
    return _params(free, best.x)


def fit_model(renderings: Renderings, free: tuple[str, ...], tables: Tables, name: str
              ) -> Fitted:
    """One nested model at its best: yaws on the grid (if free), the rest by Nelder-Mead."""
    settings = renderings.settings

    def rms(yaws: tuple[float, float], p: Continuous) -> float:
        return renderings.compare(yaws, p, "exp2", tables.dark).rms_mean_mm

    pairs = [(a, b) for a in settings.yaws_deg for b in settings.yaws_deg] \
        if "yaws" in free else [(0.0, 0.0)]
    if len(pairs) > settings.refine_top:  # screen the yaw pairs on a coarse grid first
        coarse = [Continuous(excess_mm=e, sigma_bias=b, offsets_mm=(-d / 2, d / 2))
                  for e in (10.0, 30.0) for d in (0.0, 30.0) for b in (0.0, 3.0)]
        pairs = sorted(pairs, key=lambda ab: min(rms(ab, p) for p in coarse))[
            :settings.refine_top]
    best: tuple[float, tuple[float, float], Continuous] | None = None
    for yaws in pairs:
        def objective(q: Continuous, yaws: tuple[float, float] = yaws) -> float:
            return rms(yaws, q)

        p = _minimise(objective, free)
        score = rms(yaws, p)
        if best is None or score < best[0]:
            best = (score, yaws, p)
    assert best is not None
    _, yaws, p = best
    world = replace(renderings.world, yaws_deg=yaws)
    return Fitted(name, world, p, renderings.compare(yaws, p, "exp2", tables.dark), free)


def dark_fit(tables: Tables, orientation: dict[str, OrientationResult],
             settings: Settings) -> dict[str, list[Fitted]]:
    """Stage 2: the nested models for each convention at its best orientation."""
    out: dict[str, list[Fitted]] = {}
    for convention in SIM_DISTANCE_MODELS:
        o = orientation[convention]
        renderings = Renderings(World(convention=convention, rolls_deg=(o.roll_deg, o.roll_deg),
                                      mirrored=(o.mirrored, o.mirrored)), settings)
        out[convention] = [fit_model(renderings, free, tables, name) for name, free in MODELS]
    return out


SENSITIVITY: tuple[tuple[str, dict[str, float]], ...] = (
    ("field of view 56 deg", {"fov_deg": 56.0}),
    ("field of view 64 deg", {"fov_deg": 64.0}),
    ("zone edges blurred 1.5 deg", {"blur_deg": 1.5}),
    ("far wall at 1.8 m", {"far_wall_mm": 1800.0}),
)
"""Stage 2b: discrete alternatives re-fitted around the best model (yaws within 2 deg)."""


def sensitivity(best: Fitted, tables: Tables, settings: Settings) -> list[Fitted]:
    """Stage 2b: the best model re-fitted under each alternative of :data:`SENSITIVITY`."""
    out = []
    for name, change in SENSITIVITY:
        y1, y2 = best.world.yaws_deg
        local = replace(settings, yaws_deg=tuple(sorted({y1 - 2, y1, y1 + 2, y2 - 2, y2,
                                                          y2 + 2})))
        renderings = Renderings(replace(best.world, **change), local)  # type: ignore[arg-type]
        out.append(fit_model(renderings, best.free, tables, name))
    return out


def choose(dark: dict[str, list[Fitted]]) -> Fitted:
    """The model the defaults take: the smallest RMS of the per-spot mean errors among the
    physically possible ones (a range excess is light arriving late: never negative)."""
    candidates = [f for rows in dark.values() for f in rows if f.params.excess_mm >= 0.0]
    return min(candidates, key=lambda f: f.comparison.rms_mean_mm)


# -- stage 3 ---------------------------------------------------------------------------


def noise_fit(best: Fitted, tables: Tables, settings: Settings) -> tuple[float, Comparison]:
    """Stage 3: the noise scale minimising the RMS log ratio of exp2's std (8 cells)."""
    renderings = Renderings(best.world, settings)
    yaws = best.world.yaws_deg

    def cost(scale: float) -> tuple[float, Comparison]:
        c = renderings.compare(yaws, replace(best.params, noise_scale=scale), "exp2",
                               tables.dark)
        return _log_std_rms(c), c

    grid = [round(0.6 + 0.1 * k, 2) for k in range(15)]
    scale = min(grid, key=lambda s: cost(s)[0])
    return scale, cost(scale)[1]


def _log_std_rms(c: Comparison) -> float:
    logs = [math.log(max(r, 1e-3)) for s in c.spots for r in s.std_ratio]
    return math.sqrt(sum(v * v for v in logs) / len(logs))


# -- stage 4 ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RoomResult:
    ambient_kcps: float
    noise_gain: float
    detect_snr: float
    valid: bool
    std_log_rms: float
    swapped: Comparison
    as_printed: Comparison


ROOM_AMBIENT_KCPS = (0.5, 1.0, 2.0)
ROOM_NOISE_GAINS = (1.0, 10.0, 40.0, 150.0)
ROOM_DETECT_SNR = (2.0, 3.0)


def room_fit(best: Fitted, noise_scale: float, tables: Tables, settings: Settings
             ) -> list[RoomResult]:
    """Stage 4: ambient rate x timing-noise gain x detection threshold on exp1's std."""
    params = replace(best.params, noise_scale=noise_scale)
    out: list[RoomResult] = []
    for detect in ROOM_DETECT_SNR:
        for ambient in ROOM_AMBIENT_KCPS:
            for gain in ROOM_NOISE_GAINS:
                world = replace(best.world, lighting="room", room_ambient_kcps=ambient,
                                ambient_noise_gain=gain, detect_snr=detect)
                renderings = Renderings(world, settings)
                yaws = world.yaws_deg
                swapped = renderings.compare(yaws, params, "exp1", tables.room)
                printed = renderings.compare(yaws, params, "exp1", tables.room_as_printed)
                valid = min(s.sim.valid for s in swapped.spots) >= 0.9
                out.append(RoomResult(ambient, gain, detect, valid,
                                      _log_std_rms(swapped) if valid else math.inf,
                                      swapped, printed))
    out.sort(key=lambda r: r.std_log_rms)
    return out


def dark_with(best: Fitted, noise_scale: float, detect_snr: float, tables: Tables,
              settings: Settings) -> Comparison:
    """The dark fit re-checked at the detection threshold the room stage chose."""
    world = replace(best.world, detect_snr=detect_snr)
    return Renderings(world, settings).compare(
        world.yaws_deg, replace(best.params, noise_scale=noise_scale), "exp2", tables.dark)
