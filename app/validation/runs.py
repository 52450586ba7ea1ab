"""Simulated zone readings at the paper's spots, and what the paper's program makes of them.

A fit needs the program's output for thousands of parameter sets. Rendering frames for
each would take hours, so the continuous parameters are applied to recorded renderings
instead. A :class:`SensorRun` holds one sensor's 4x4 distances at each of the paper's four
spots, rendered three times with the same seeds: noise-free, noise-free with a reference
range excess on the target, and with noise. The simulator computes a reading as

    range_scale * (r + excess) * factor + sigma_bias * sigma + noise_scale * sigma * N(0, 1)

(``drivers/sim/scene.py``), which is linear in the four continuous parameters once the
zone's chosen peak is fixed, and the peak is chosen before any noise. So
:func:`readings` rebuilds any parameter set from the three renderings exactly, up to the
rounding to whole millimetres (at most 1 mm), and zones that dropped out or returned an
outlier keep their noisy value. Only discrete settings (distance convention, orientation,
yaw, field of view, zone blur, lighting) need new renderings. ``tof-tracker validate``
checks its final answer with the real simulator (:mod:`app.validation.fit`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from drivers.sim.motion import Schedule, Segment
from drivers.sim.physics import IDEAL, Physics, SimDistanceModel
from drivers.sim.scenarios import PAPER_POSITIONS_MM
from drivers.sim.scene import Lighting, Scene, SensorError
from drivers.sim.targets import SimTarget
from tracking.paper_program import program_minima, triangulate_many

SPOTS_MM: tuple[tuple[float, float], ...] = tuple(xy for _, xy in PAPER_POSITIONS_MM)
"""The paper's four spots, in the order of its dark experiment's table."""
SENSORS = ("left", "right")
EXCESS_REF_MM = 100.0
FRAME_HZ = 15.0
_FAILED_SIGMAS = 8.0

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class World:
    """The discrete settings of a rendering (continuous ones: :class:`Continuous`)."""

    convention: SimDistanceModel = "axial"
    rolls_deg: tuple[float, float] = (0.0, 0.0)
    mirrored: tuple[bool, bool] = (False, False)
    yaws_deg: tuple[float, float] = (0.0, 0.0)
    fov_deg: float = 60.0
    blur_deg: float = 0.0
    lighting: Lighting = "dark"
    room_ambient_kcps: float | None = None
    """The ``room`` preset's ambient rate (None: the ideal physics' 3 kcps/SPAD)."""
    far_wall_mm: float = 2500.0
    detect_snr: float = 3.0
    ambient_noise_gain: float = 1.0

    def physics(self, **continuous: float) -> Physics:
        """This world as a :class:`Physics` (plus any continuous values given)."""
        ambient = dict(IDEAL.ambient_kcps)
        if self.room_ambient_kcps is not None:
            ambient["room"] = self.room_ambient_kcps
        return IDEAL.replace(distance_model=self.convention, fov_deg=self.fov_deg,
                             zone_blur_deg=self.blur_deg, ambient_kcps=ambient,
                             far_wall_mm=self.far_wall_mm, detect_snr=self.detect_snr,
                             ambient_noise_gain=self.ambient_noise_gain, **continuous)

    def sensor_error(self, index: int) -> SensorError:
        """The orientation and yaw of sensor ``index`` (0: left) as a sensor error."""
        return SensorError(roll_deg=self.rolls_deg[index], yaw_deg=self.yaws_deg[index],
                           mirrored=self.mirrored[index])


@dataclass(frozen=True)
class Continuous:
    """The continuous physics a :class:`SensorRun` can be re-evaluated at."""

    excess_mm: float = 0.0
    sigma_bias: float = 0.0
    range_scale: float = 1.0
    noise_scale: float = 1.0
    offsets_mm: tuple[float, float] = (0.0, 0.0)
    """Per-sensor range offsets (left, right) on every surface."""


@dataclass(frozen=True)
class SensorRun:
    """One sensor's 4x4 distances at each spot, shape (spots, frames, 16) (module doc)."""

    plain: FloatArray
    soaked: FloatArray
    noisy: FloatArray
    sigma: FloatArray
    failed: NDArray[np.bool_] = field(init=False)

    def __post_init__(self) -> None:
        noise = self.noisy - self.plain
        dropped = (self.noisy == 0) != (self.plain == 0)
        wild = np.abs(noise) > _FAILED_SIGMAS * self.sigma + 3.0
        object.__setattr__(self, "failed", dropped | wild)


def spot_schedule(frames_per_spot: int) -> tuple[Schedule, list[list[float]]]:
    """The target at each spot in turn, and the frame times at each (whole frames apart)."""
    hold = (frames_per_spot + 2) / FRAME_HZ
    segments, times = [], []
    for i, xy in enumerate(SPOTS_MM):
        t0 = i * hold
        segments.append(Segment(t0, t0 + hold, f"S{i}", xy))
        times.append([t0 + (k + 1) / FRAME_HZ for k in range(frames_per_spot)])
    return Schedule(tuple(segments)), times


def render(world: World, sensor_index: int, seeds: tuple[int, ...], frames_per_spot: int,
           physics: Physics | None = None) -> SensorRun:
    """Render one sensor's frames at the four spots (three renderings, module doc)."""
    schedule, times = spot_schedule(frames_per_spot)
    sensor_id = SENSORS[sensor_index]
    base = world.physics() if physics is None else physics

    def scene(noise: bool, excess: float, seed: int) -> Scene:
        return Scene.paper_rig(
            targets=[SimTarget(schedule)], lighting=world.lighting, seed=seed, noise=noise,
            physics=base.replace(target_excess_mm=excess),
            sensor_errors={sensor_id: world.sensor_error(sensor_index)})

    def grid(sc: Scene, seed_times: list[list[float]]) -> tuple[FloatArray, FloatArray]:
        dist, sigma = [], []
        for spot_times in seed_times:
            frames = [sc.measure(sensor_id, 16, t) for t in spot_times]
            dist.append([f.distance_mm for f in frames])
            sigma.append([f.range_sigma_mm for f in frames])
        return np.asarray(dist, dtype=np.float64), np.asarray(sigma, dtype=np.float64)

    first = [[t[0]] for t in times]
    plain, _ = grid(scene(False, 0.0, 0), first)
    soaked, _ = grid(scene(False, EXCESS_REF_MM, 0), first)
    noisy_parts, sigma_parts = [], []
    for seed in seeds:
        d, s = grid(scene(True, 0.0, seed), times)
        noisy_parts.append(d)
        sigma_parts.append(s)
    noisy = np.concatenate(noisy_parts, axis=1)
    n = noisy.shape[1]
    return SensorRun(np.repeat(plain, n, axis=1), np.repeat(soaked, n, axis=1), noisy,
                     np.concatenate(sigma_parts, axis=1))


def readings(run: SensorRun, p: Continuous, offset_mm: float = 0.0) -> IntArray:
    """The 4x4 distances the sensor would have read at these continuous values."""
    base = run.plain + (p.excess_mm / EXCESS_REF_MM) * (run.soaked - run.plain)
    value = (p.range_scale * base + offset_mm + p.sigma_bias * run.sigma
             + p.noise_scale * (run.noisy - run.plain))
    value = np.where(run.failed, run.noisy, value)
    value = np.where((run.plain == 0) & (run.noisy == 0), 0.0, value)
    return np.maximum(np.rint(value), 0.0).astype(np.int64)


def program_positions(one: SensorRun, two: SensorRun, p: Continuous, *, exact: bool = False
                      ) -> FloatArray:
    """The program's (x, y) per spot and frame, shape (spots, frames, 2); NaN where it would
    have divided by zero."""
    a, b = program_minima(readings(one, p, p.offsets_mm[0]), readings(two, p, p.offsets_mm[1]))
    x, y, _, _ = triangulate_many(a, b, exact=exact)
    return np.stack([x, y], axis=-1)
