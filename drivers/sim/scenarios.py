"""Named, timed scenes for ``tof-tracker simulate`` / ``record --sim`` and for tests.

``paper-dark`` / ``paper-room`` reproduce the paper's experiments: 5 s of empty frame, then
the target 10 s at each marked spot. The spots follow the order of the dark experiment
(exp2) in the paper's Table 2 (``paper_tables.csv``): P1 (330, 330), P2 (660, 330),
P3 (660, 660), P4 (330, 660). The room-light experiment's table prints P3 as (330, 660),
but its estimates cluster near (660, 660) and its P4 estimates near x = 230, so its printed
labels look swapped; one order for both keeps the two scenarios comparable.
"""

from __future__ import annotations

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
    demo_walk,
    person_crossings,
    random_walk,
)
from drivers.sim.scene import (
    LIGHTINGS,
    PERSON_RADIUS_MM,
    PERSON_REFLECTANCE,
    Lighting,
    Scene,
    SensorError,
    SimTarget,
    TargetOrder,
    frame_interior_mm,
)
from tracking.frames import ZoneFrame
from tracking.geometry import grid_size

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

    @property
    def target_radius_mm(self) -> float:
        return self.scene.targets[0].radius_mm if self.scene.targets else 50.0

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


def _paper(lighting: Lighting, seed: int, errors: Errors) -> tuple[Scene, float, str]:
    segments = [Segment(0.0, PAPER_EMPTY_S, None, None)]
    t = PAPER_EMPTY_S
    for label, xy in PAPER_POSITIONS_MM:
        segments.append(Segment(t, t + PAPER_HOLD_S, label, xy))
        t += PAPER_HOLD_S
    scene = Scene.paper_rig(lighting=lighting, seed=seed, sensor_errors=errors,
                            targets=[SimTarget(Schedule(tuple(segments)))])
    return scene, t, (f"the paper's experiment ({lighting}): {PAPER_EMPTY_S:g} s empty frame, "
                      f"then P1-P4 for {PAPER_HOLD_S:g} s each")


def _walk(lighting: Lighting, seed: int, errors: Errors) -> tuple[Scene, float, str]:
    duration = 60.0
    path = person_crossings(seed, duration, frame_interior_mm())
    person = SimTarget(path, radius_mm=PERSON_RADIUS_MM, reflectance=PERSON_REFLECTANCE)
    return (Scene.paper_rig(lighting=lighting, seed=seed, sensor_errors=errors, targets=[person],
                            target_radius_mm=PERSON_RADIUS_MM), duration,
            "a person (150 mm radius cylinder) walking in through the open side at 1 m/s, "
            "stopping at random spots and walking out again; label null while outside")


DEMO_LOOP_S = 60.0
"""One lap of the ``serve --sim`` demo; the service's clock loops over it."""


def _demo(lighting: Lighting, seed: int, errors: Errors) -> tuple[Scene, float, str]:
    path = demo_walk(seed, DEMO_LOOP_S, frame_interior_mm())
    return (Scene.paper_rig(lighting=lighting, seed=seed, sensor_errors=errors,
                            targets=[SimTarget(path)]), DEMO_LOOP_S,
            "the serve --sim demo: 4 s of empty frame, then the paper's target carried in "
            "through the open side and from spot to spot at walking pace (0.25-0.45 m/s, "
            "short stops), back to the open side and lifted away; in view 92 % of the "
            "minute")


def _static(lighting: Lighting, seed: int, errors: Errors) -> tuple[Scene, float, str]:
    target = SimTarget(Still(500.0, 500.0, "C"))
    return (Scene.paper_rig(lighting=lighting, seed=seed, sensor_errors=errors,
                            targets=[target]), 30.0,
            "the paper's target standing still at (500, 500)")


def _empty(lighting: Lighting, seed: int, errors: Errors) -> tuple[Scene, float, str]:
    return (Scene.paper_rig(lighting=lighting, seed=seed, sensor_errors=errors), 10.0,
            "the empty frame")


def _random_walk(lighting: Lighting, seed: int, errors: Errors) -> tuple[Scene, float, str]:
    x0, y0, x1, y1 = frame_interior_mm()
    m = 120.0
    path = random_walk(seed, 60.0, (x0 + m, y0 + m + 100.0, x1 - m, y1 - m), label="rw")
    return (Scene.paper_rig(lighting=lighting, seed=seed, sensor_errors=errors,
                            targets=[SimTarget(path)]), 60.0,
            "the paper's target random-walking inside the frame at 0.3 m/s")


def _two_targets(lighting: Lighting, seed: int, errors: Errors) -> tuple[Scene, float, str]:
    x0, y0, x1, y1 = frame_interior_mm()
    m = 120.0
    path = random_walk(seed, 60.0, (x0 + m, y0 + m + 100.0, x1 - m, y1 - m), label="rw")
    second = SimTarget(Still(700.0, 750.0, None))
    return (Scene.paper_rig(lighting=lighting, seed=seed, sensor_errors=errors,
                            targets=[SimTarget(path), second]), 60.0,
            "a random-walking target plus a second, unlabelled one standing at (700, 750)")


_BUILDERS: dict[str, tuple[Lighting, Callable[[Lighting, int, Errors],
                                               tuple[Scene, float, str]]]] = {
    "paper-dark": ("dark", _paper),
    "paper-room": ("room", _paper),
    "walk": ("room", _walk),
    "static": ("dark", _static),
    "empty": ("dark", _empty),
    "random-walk": ("dark", _random_walk),
    "two-targets": ("dark", _two_targets),
    "demo": ("room", _demo),
}
SCENARIOS: tuple[str, ...] = tuple(_BUILDERS)


def sensor_errors_for(seed: int, sensor_ids: tuple[str, ...] = ("left", "right")) -> Errors:
    """Random mounting and ranging errors per sensor, drawn from ``seed`` (reproducible)."""
    rng = np.random.default_rng([seed, 0xE770])
    return {sid: SensorError.random(rng) for sid in sensor_ids}


def make_scenario(name: str, seed: int = 0, resolution: int = 16, ranging_hz: float = 15,
                  lighting: Lighting | None = None,
                  target_order: TargetOrder = "strongest", imperfect: bool = False) -> Scenario:
    """Build a named scenario; ValueError naming the allowed values on bad input.

    ``imperfect`` gives each sensor random mounting and range errors (see
    :class:`drivers.sim.scene.SensorError`); the header keeps the nominal rig and ``meta``
    records the true errors as ground truth (for checking calibration, never for tracking).
    """
    if name not in _BUILDERS:
        raise ValueError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    grid_size(resolution)
    low, high = FREQ_LIMITS_HZ[resolution]
    if not low <= ranging_hz <= high:
        raise ValueError(f"ranging_hz {ranging_hz:g}: at resolution {resolution} the chip "
                         f"allows {low:g}-{high:g} Hz")
    default_lighting, build = _BUILDERS[name]
    chosen = default_lighting if lighting is None else lighting
    if chosen not in LIGHTINGS:
        raise ValueError(f"lighting must be one of {', '.join(LIGHTINGS)}, got {chosen!r}")
    errors = sensor_errors_for(seed) if imperfect else {}
    scene, duration, description = build(chosen, seed, errors)
    meta: dict[str, Any] = {
        "simulator": "drivers.sim", "scenario": name, "seed": seed, "lighting": chosen,
        "target_order": target_order, "distance_model": scene.distance_model,
        "description": description}
    if errors:
        meta["sensor_errors_truth"] = {sid: e.to_dict() for sid, e in errors.items()}
    return Scenario(name, scene, duration, resolution, float(ranging_hz), description,
                    target_order, meta)
