"""Named, timed scenes for ``tof-tracker simulate`` / ``record --sim`` and for tests.

``paper-dark`` / ``paper-room`` reproduce the paper's experiments: 5 s of empty frame, then
the target 10 s at each marked spot. The spots follow the order of the dark experiment
(exp2) in the paper's Table 2 (``paper_tables.csv``): P1 (330, 330), P2 (660, 330),
P3 (660, 660), P4 (330, 660). The room-light experiment's table prints P3 as (330, 660),
but its estimates cluster near (660, 660) and its P4 estimates near x = 230, so its printed
labels look swapped; one order for both keeps the two scenarios comparable.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drivers.recording import Truth
from drivers.registers import FREQ_LIMITS_HZ
from drivers.sim.motion import (
    Schedule,
    Segment,
    Still,
    Trajectory,
    demo_walk,
    person_crossings,
    random_walk,
)
from drivers.sim.physics import Physics, physics_preset
from drivers.sim.rigs import Deviations, Extra, deviations_for, imperfect_deviations
from drivers.sim.scene import (
    LIGHTINGS,
    Lighting,
    Scene,
    SensorError,
    TargetOrder,
    frame_interior_mm,
)
from drivers.sim.targets import (
    PERSON_RADIUS_MM,
    PERSON_REFLECTANCE,
    TARGET_REFLECTANCE,
    SimTarget,
    TargetShape,
)
from tracking.frames import ZoneFrame
from tracking.geometry import Rig, grid_size

PAPER_POSITIONS_MM: tuple[tuple[str, tuple[float, float]], ...] = (
    ("P1", (330.0, 330.0)),
    ("P2", (660.0, 330.0)),
    ("P3", (660.0, 660.0)),
    ("P4", (330.0, 660.0)),
)
PAPER_EMPTY_S = 5.0
PAPER_HOLD_S = 10.0
Errors = dict[str, SensorError]


@dataclass
class Scenario:
    """A scene plus how long it runs and how it is sampled."""

    name: str
    scene: Scene
    duration_s: float
    resolution: int
    ranging_hz: float
    description: str
    target_order: TargetOrder = "strongest"
    meta: dict[str, Any] = field(default_factory=dict)
    target_radius_mm: float = 50.0
    """The configured (nominal) target radius: what the header says."""

    def nominal_rig(self) -> Rig:
        """The rig a recording's header carries: poses, resolution and radius as configured,
        the ``axial`` distance model; nothing of what the simulator did differently."""
        return Rig(self.scene.rig.sensors, self.resolution, self.target_radius_mm, "axial")

    def items(self, seconds: float | None = None) -> Iterator[ZoneFrame | Truth]:
        """Frames of every sensor at the ranging rate, in time order, with truth changes.

        A truth item is emitted before the frames of the first tick where the truth differs
        from the last one emitted (label, or position by more than 0.5 mm), so moving targets
        get a truth line per frame and still ones one per spot.
        """
        duration = self.duration_s if seconds is None else seconds
        period = 1.0 / self.ranging_hz
        last: tuple[str | None, float, float] | str | None = "unset"
        k = 0
        while True:
            t = round(k * period, 6)
            if t >= duration - 1e-9:
                return
            now = self.scene.truth(t)
            if _changed(last, now):
                yield (Truth(t, None) if now is None else Truth(t, now[0], now[1], now[2]))
                last = now
            for sensor_id in self.scene.sensor_ids:
                yield self.scene.measure(sensor_id, self.resolution, t,
                                         target_order=self.target_order, seq=k)
            k += 1


def _changed(last: object, now: tuple[str, float, float] | None) -> bool:
    if last == "unset":
        return True
    if last is None or now is None:
        return last is not now
    assert isinstance(last, tuple)
    return bool(last[0] != now[0] or abs(last[1] - now[1]) > 0.5 or abs(last[2] - now[2]) > 0.5)


PAPER_ROLLS_DEG: tuple[float, float] = (135.0, 135.0)
"""The paper's sensors in their brackets: rolled so that the zone grid's anti-diagonal
(zones 12, 9, 6, 3, the ones its program reads) is level, zone 12 on the sensor's left
(``tof-tracker validate`` stage 1). A fitted fact about the paper's rig, not part of the
configuration (whose default roll is 0, contracts.md): the header keeps roll 0 and the
roll is one more deviation the estimator must find for itself (:func:`_with_paper_rolls`)."""
PAPER_RIG_ERRORS: dict[str, SensorError] = {
    "left": SensorError(yaw_deg=-2.0, range_offset_mm=-15.3),
    "right": SensorError(yaw_deg=2.0, range_offset_mm=15.3),
}
"""How the paper's rig differed from its nominal poses (stage 2 of the fit): yaw errors of
its brackets and the two modules' range offsets (their difference; the common part is
not separable from the target's range excess). Not in the header."""


def _scene(lighting: Lighting, seed: int, dev: Deviations, targets: list[SimTarget]) -> Scene:
    """The paper's frame with these targets, the deviations' world and its extra people."""
    extras = [_extra(name, seed) for name in dev.extras]
    return Scene.paper_rig(lighting=lighting, seed=seed, sensor_errors=dev.sensor_errors,
                           targets=[*targets, *extras], physics=dev.physics,
                           mount_height_mm=dev.mount_height_mm)


def _extra(name: str, seed: int) -> SimTarget:
    """An unlabelled person: beyond the open side, or walking through the frame."""
    x0, _, x1, y1 = frame_interior_mm()
    if name == "outside":
        rng = np.random.default_rng([seed, 0x0B5])
        path = random_walk(seed + 7, 600.0, (x0 + 100.0, y1 + 250.0, x1 - 100.0, y1 + 700.0),
                           speed_mm_s=float(rng.uniform(0.0, 400.0)) or 1.0)
        return SimTarget(path, radius_mm=PERSON_RADIUS_MM, reflectance=PERSON_REFLECTANCE,
                         shape="person")
    crossing = person_crossings(seed + 11, 600.0, frame_interior_mm(), label="other")
    unlabelled = dataclasses.replace(crossing, label=None, inside=None)
    return SimTarget(unlabelled, reflectance=PERSON_REFLECTANCE, shape="person")


def _target(trajectory: Trajectory, radius_mm: float, dev: Deviations,
            shape: TargetShape = "cylinder", reflectance: float = TARGET_REFLECTANCE
            ) -> SimTarget:
    """The scenario's target with the deviations' true radius and shape."""
    return SimTarget(trajectory, radius_mm=radius_mm * dev.radius_scale,
                     reflectance=reflectance, shape=dev.target_shape or shape)


def _with_paper_rolls(dev: Deviations) -> Deviations:
    """These deviations with the paper's bracket rolls added to the sensors' true poses."""
    errors = dict(dev.sensor_errors)
    for sensor_id, roll in zip(("left", "right"), PAPER_ROLLS_DEG, strict=True):
        error = errors.get(sensor_id, SensorError())
        errors[sensor_id] = dataclasses.replace(error, roll_deg=error.roll_deg + roll)
    return dataclasses.replace(dev, sensor_errors=errors)


def _paper(lighting: Lighting, seed: int, dev: Deviations) -> tuple[Scene, float, str]:
    segments = [Segment(0.0, PAPER_EMPTY_S, None, None)]
    t = PAPER_EMPTY_S
    for label, xy in PAPER_POSITIONS_MM:
        segments.append(Segment(t, t + PAPER_HOLD_S, label, xy))
        t += PAPER_HOLD_S
    target = _target(Schedule(tuple(segments)), 50.0, dev)
    return (_scene(lighting, seed, dev, [target]), t,
            f"the paper's experiment ({lighting}): {PAPER_EMPTY_S:g} s empty frame, then "
            f"P1-P4 for {PAPER_HOLD_S:g} s each")


def _walk(lighting: Lighting, seed: int, dev: Deviations) -> tuple[Scene, float, str]:
    duration = 60.0
    path = person_crossings(seed, duration, frame_interior_mm())
    person = _target(path, PERSON_RADIUS_MM, dev, reflectance=PERSON_REFLECTANCE)
    return (_scene(lighting, seed, dev, [person]), duration,
            "a person (150 mm radius cylinder) walking in through the open side at 1 m/s, "
            "stopping at random spots and walking out again; label null while outside")


DEMO_LOOP_S = 60.0
"""One lap of the ``serve --sim`` demo; the service's clock loops over it."""


def _demo(lighting: Lighting, seed: int, dev: Deviations) -> tuple[Scene, float, str]:
    target = _target(demo_walk(seed, DEMO_LOOP_S, frame_interior_mm()), 50.0, dev)
    return (_scene(lighting, seed, dev, [target]), DEMO_LOOP_S,
            "the serve --sim demo: 4 s of empty frame, then the paper's target carried in "
            "through the open side and from spot to spot at walking pace (0.25-0.45 m/s, "
            "short stops), back to the open side and lifted away; in view 92 % of the "
            "minute")


def _walk_legs(lighting: Lighting, seed: int, dev: Deviations) -> tuple[Scene, float, str]:
    duration = 60.0
    path = person_crossings(seed, duration, frame_interior_mm())
    person = _target(path, PERSON_RADIUS_MM, dev, shape="person",
                     reflectance=PERSON_REFLECTANCE)
    return (_scene(lighting, seed, dev, [person]), duration,
            "the walk with a person on two legs below a torso (drivers/sim/targets.py) "
            "instead of a cylinder; the truth is the point between the legs")


def _static(lighting: Lighting, seed: int, dev: Deviations) -> tuple[Scene, float, str]:
    target = _target(Still(500.0, 500.0, "C"), 50.0, dev)
    return (_scene(lighting, seed, dev, [target]), 30.0,
            "the paper's target standing still at (500, 500)")


def _empty(lighting: Lighting, seed: int, dev: Deviations) -> tuple[Scene, float, str]:
    return _scene(lighting, seed, dev, []), 10.0, "the empty frame"


def _wander_bounds() -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = frame_interior_mm()
    m = 120.0
    return (x0 + m, y0 + m + 100.0, x1 - m, y1 - m)


def _random_walk(lighting: Lighting, seed: int, dev: Deviations) -> tuple[Scene, float, str]:
    path = random_walk(seed, 60.0, _wander_bounds(), label="rw")
    return (_scene(lighting, seed, dev, [_target(path, 50.0, dev)]), 60.0,
            "the paper's target random-walking inside the frame at 0.3 m/s")


def _two_targets(lighting: Lighting, seed: int, dev: Deviations) -> tuple[Scene, float, str]:
    path = random_walk(seed, 60.0, _wander_bounds(), label="rw")
    second = _target(Still(700.0, 750.0, None), 50.0, dev)
    return (_scene(lighting, seed, dev, [_target(path, 50.0, dev), second]), 60.0,
            "a random-walking target plus a second, unlabelled one standing at (700, 750)")


Builder = Callable[[Lighting, int, Deviations], tuple[Scene, float, str]]
_BUILDERS: dict[str, tuple[Lighting, float, Builder]] = {
    "paper-dark": ("dark", 50.0, _paper),
    "paper-room": ("room", 50.0, _paper),
    "walk": ("room", PERSON_RADIUS_MM, _walk),
    "walk-legs": ("room", PERSON_RADIUS_MM, _walk_legs),
    "static": ("dark", 50.0, _static),
    "empty": ("dark", 50.0, _empty),
    "random-walk": ("dark", 50.0, _random_walk),
    "two-targets": ("dark", 50.0, _two_targets),
    "demo": ("room", 50.0, _demo),
}
SCENARIOS: tuple[str, ...] = tuple(_BUILDERS)
PAPER_SCENARIOS = ("paper-dark", "paper-room")


def sensor_errors_for(seed: int, sensor_ids: tuple[str, ...] = ("left", "right")) -> Errors:
    """Random mounting and ranging errors per sensor, drawn from ``seed`` (reproducible)."""
    return imperfect_deviations(seed, physics_preset(None), sensor_ids).sensor_errors


def make_scenario(name: str, seed: int = 0, resolution: int = 16, ranging_hz: float = 15,
                  lighting: Lighting | None = None,
                  target_order: TargetOrder = "strongest", imperfect: bool = False, *,
                  rig: str = "nominal", rig_seed: int | None = None,
                  physics: Physics | str | None = None,
                  extras: tuple[Extra, ...] = (),
                  deviations: Deviations | None = None) -> Scenario:
    """Build a named scenario; ValueError naming the allowed values on bad input.

    ``rig`` is the kind of deviations from the nominal rig (:mod:`drivers.sim.rigs`:
    ``nominal``, ``imperfect``, ``random``) drawn from ``rig_seed`` (default: ``seed``),
    ``physics`` the world's preset (default ``fitted``), ``extras`` extra people;
    ``imperfect=True`` is ``rig="imperfect"``. ``deviations`` gives them directly instead.
    The paper's scenarios on the nominal rig carry the paper rig's fitted errors
    (:data:`PAPER_RIG_ERRORS`); a rig kind or ``deviations`` replaces them.
    The header rig (:meth:`Scenario.nominal_rig`) never shows them; ``meta["sim_truth"]``
    records them as provenance (for checking calibration, never for tracking).
    """
    if name not in _BUILDERS:
        raise ValueError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    grid_size(resolution)
    low, high = FREQ_LIMITS_HZ[resolution]
    if not low <= ranging_hz <= high:
        raise ValueError(f"ranging_hz {ranging_hz:g}: at resolution {resolution} the chip "
                         f"allows {low:g}-{high:g} Hz")
    default_lighting, nominal_radius, build = _BUILDERS[name]
    chosen = default_lighting if lighting is None else lighting
    if chosen not in LIGHTINGS:
        raise ValueError(f"lighting must be one of {', '.join(LIGHTINGS)}, got {chosen!r}")
    if deviations is None:
        kind = "imperfect" if imperfect else rig
        deviations = deviations_for(kind, seed if rig_seed is None else rig_seed, physics)
        if kind == "nominal" and name in PAPER_SCENARIOS:  # the paper's own rig, as fitted
            deviations = dataclasses.replace(deviations, sensor_errors=dict(PAPER_RIG_ERRORS))
    dev = deviations.with_extras(extras)
    if name in PAPER_SCENARIOS and dev.kind != "ideal":
        dev = _with_paper_rolls(dev)  # the brackets, on every rig but the ideal one
    scene, duration, description = build(chosen, seed, dev)
    meta: dict[str, Any] = {
        "simulator": "drivers.sim", "scenario": name, "seed": seed, "lighting": chosen,
        "target_order": target_order, "distance_model": "axial",
        "description": description, "sim_truth": dev.to_meta()}
    if dev.sensor_errors:
        meta["sensor_errors_truth"] = {sid: e.to_dict() for sid, e in dev.sensor_errors.items()}
    return Scenario(name, scene, duration, resolution, float(ranging_hz), description,
                    target_order, meta, nominal_radius)
