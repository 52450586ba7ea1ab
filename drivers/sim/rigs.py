"""What a simulated rig does differently from its header, and the seeded randomised rig.

A recording's header holds the nominal rig: what a user would have configured (sensor
poses, target radius, the ``axial`` distance model). A :class:`Deviations` is everything
the simulated world does differently, none of which any estimator, background model or
tracker is told: per-sensor :class:`~drivers.sim.scene.SensorError` (pose, orientation,
range offset and scale, field of view, per-zone bias, noise above the reported sigma), the
world's :class:`~drivers.sim.physics.Physics` (distance convention, range excess on the
target, ambient light), the target's true radius and shape, the floor's height, and extra
people: one standing or walking beyond the frame's open side, a second person inside.
:meth:`Deviations.to_meta` goes into the header's ``meta["sim_truth"]`` for provenance.

Rig kinds (``tof-tracker simulate --rig KIND --rig-seed N``, :func:`deviations_for`):

* ``nominal``: the scenario's own rig: for ``paper-dark``/``paper-room`` the paper's rig as
  fitted (its brackets' roll in the header, its yaw errors and module offsets not), for the
  others the header's rig exactly. The physics (``--physics``) applies either way.
* ``ideal``: the configuration's default rig (no roll) and nothing hidden, for every
  scenario; with ``--physics ideal`` the simulator as it was before the fit.
* ``imperfect``: small mounting and ranging errors of a hand-built rig
  (:meth:`SensorError.random`), the earlier ``--imperfect``.
* ``random``: everything drawn from the ranges of :func:`random_deviations` (documented
  there, with the reason for each), seeded: the same seed gives the same rig.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from drivers.sim.physics import SIM_DISTANCE_MODELS, Physics, physics_preset
from drivers.sim.scene import MOUNT_HEIGHT_MM, SensorError
from drivers.sim.targets import TargetShape

RigKind = Literal["nominal", "ideal", "imperfect", "random"]
RIG_KINDS: tuple[RigKind, ...] = ("nominal", "ideal", "imperfect", "random")
Extra = Literal["outside", "second-person"]
EXTRAS: tuple[Extra, ...] = ("outside", "second-person")
"""``outside``: a person beyond the frame's open side (in view, not in the tracked area);
``second-person``: another person walking through the frame (unlabelled)."""


@dataclass(frozen=True)
class Deviations:
    """The simulated world's departures from the nominal rig (module doc)."""

    physics: Physics = field(default_factory=lambda: physics_preset(None))
    sensor_errors: dict[str, SensorError] = field(default_factory=dict)
    radius_scale: float = 1.0
    """The target's true radius over the configured one."""
    target_shape: TargetShape | None = None
    """Overrides the scenario's target shape (None: the scenario's own)."""
    mount_height_mm: float = MOUNT_HEIGHT_MM
    extras: tuple[Extra, ...] = ()
    kind: RigKind = "nominal"
    seed: int = 0

    def __post_init__(self) -> None:
        unknown = set(self.extras) - set(EXTRAS)
        if unknown:
            raise ValueError(f"unknown extras {sorted(unknown)}; choose from {', '.join(EXTRAS)}")
        if not 0.2 <= self.radius_scale <= 5.0:
            raise ValueError(f"radius_scale must be between 0.2 and 5, got {self.radius_scale}")

    def with_extras(self, extras: tuple[Extra, ...]) -> Deviations:
        """These deviations plus the given extra people (duplicates dropped)."""
        return dataclasses.replace(self, extras=tuple(dict.fromkeys((*self.extras, *extras))))

    def to_meta(self) -> dict[str, Any]:
        """Plain data for the header's ``meta["sim_truth"]`` (never read by the tracking)."""
        return {
            "rig": self.kind, "rig_seed": self.seed, "physics": self.physics.to_dict(),
            "sensor_errors": {sid: e.to_dict() for sid, e in self.sensor_errors.items()},
            "radius_scale": round(self.radius_scale, 4), "target_shape": self.target_shape,
            "mount_height_mm": round(self.mount_height_mm, 1), "extras": list(self.extras)}


def imperfect_deviations(seed: int, physics: Physics,
                         sensor_ids: tuple[str, ...] = ("left", "right")) -> Deviations:
    """Small mounting and ranging errors per sensor (:meth:`SensorError.random`)."""
    rng = np.random.default_rng([seed, 0xE770])
    return Deviations(physics=physics,
                      sensor_errors={sid: SensorError.random(rng) for sid in sensor_ids},
                      kind="imperfect", seed=seed)


ORIENTATION_FLIP_P = 0.1
"""Chance per sensor of it being mounted upside down, and separately of a mirrored zone
order: the mistakes a user makes once when building the rig (assumption)."""


def random_deviations(seed: int, physics: Physics,
                      sensor_ids: tuple[str, ...] = ("left", "right")) -> Deviations:
    """A randomised rig drawn from ``seed`` around ``physics`` (reproducible).

    Ranges, all assumptions chosen to cover what the fit to the paper's tables could not
    rule out and what a hand-built rig plausibly does (``docs/validation.md``):

    * per sensor: yaw, pitch and roll errors normal with sigma 2 deg (a 3D-printed bracket
      fitted by hand); position x/y sigma 4 mm, height sigma 5 mm; upside down (roll +180)
      or mirrored zone order each with probability ``ORIENTATION_FLIP_P``; range offset
      uniform in -20..+20 mm and scale normal 1 +- 1 % (uncalibrated modules and firmware
      offsets); field of view uniform within +-3 deg of the physics' (ST gives no tolerance;
      the fit could not pin it closer); a fixed per-zone bias with sigma uniform in 0..6 mm;
      applied noise 1 to 2 times the reported sigma (the chip's own sigma is a model, not a
      measurement).
    * world: the distance convention the physics' with probability 1/2, otherwise one of
      the other two (the tables favour one, a different firmware may do otherwise); the
      range excess on the target uniform in 0..70 mm (the Table 2 back-computation spans
      about 18-68 mm); the room-light ambient rate 0.5 to 2 times the physics'.
    * target: true radius 0.8 to 1.25 times the configured one (a person is no cylinder,
      a user measures a diameter roughly); floor 350-700 mm below the sensors.
    * a person standing or walking beyond the open side with probability 1/2 (in view of
      both sensors, never in the tracked area). A second person inside the frame is never
      drawn: it changes the task; ask for it with ``extras``.
    """
    rng = np.random.default_rng([seed, 0x7A9D])
    errors: dict[str, SensorError] = {}
    for index, sid in enumerate(sensor_ids):
        flip = rng.random() < ORIENTATION_FLIP_P
        mirrored = bool(rng.random() < ORIENTATION_FLIP_P)
        errors[sid] = SensorError(
            yaw_deg=float(rng.normal(0.0, 2.0)), pitch_deg=float(rng.normal(0.0, 2.0)),
            roll_deg=float(rng.normal(0.0, 2.0)) + (180.0 if flip else 0.0),
            x_mm=float(rng.normal(0.0, 4.0)), y_mm=float(rng.normal(0.0, 4.0)),
            z_mm=float(rng.normal(0.0, 5.0)), mirrored=mirrored,
            range_offset_mm=float(rng.uniform(-20.0, 20.0)),
            range_scale=float(1.0 + rng.normal(0.0, 0.01)),
            fov_deg=float(physics.fov_deg + rng.uniform(-3.0, 3.0)),
            zone_bias_mm=float(rng.uniform(0.0, 6.0)), zone_bias_seed=seed * 16 + index,
            noise_scale=float(rng.uniform(1.0, 2.0)))
    others = [m for m in SIM_DISTANCE_MODELS if m != physics.distance_model]
    convention = physics.distance_model if rng.random() < 0.5 else others[
        int(rng.integers(len(others)))]
    ambient = dict(physics.ambient_kcps)
    ambient["room"] = float(ambient["room"] * rng.uniform(0.5, 2.0))
    world = physics.replace(
        name=f"random-{seed}", distance_model=convention,
        target_excess_mm=float(rng.uniform(0.0, 70.0)), ambient_kcps=ambient)
    extras: tuple[Extra, ...] = ("outside",) if rng.random() < 0.5 else ()
    return Deviations(physics=world, sensor_errors=errors,
                      radius_scale=float(rng.uniform(0.8, 1.25)),
                      mount_height_mm=float(rng.uniform(350.0, 700.0)), extras=extras,
                      kind="random", seed=seed)


def deviations_for(kind: str, seed: int = 0, physics: Physics | str | None = None,
                   sensor_ids: tuple[str, ...] = ("left", "right")) -> Deviations:
    """The deviations of a rig kind (module doc); ValueError naming the kinds otherwise."""
    world = physics_preset(physics)
    if kind == "nominal":
        return Deviations(physics=world, seed=seed)
    if kind == "ideal":
        return Deviations(physics=world, kind="ideal", seed=seed)
    if kind == "imperfect":
        return imperfect_deviations(seed, world, sensor_ids)
    if kind == "random":
        return random_deviations(seed, world, sensor_ids)
    raise ValueError(f"unknown rig {kind!r}; choose one of {', '.join(RIG_KINDS)}")
