"""A walking person on two legs (issue 13: <= 40 mm), tracked with the header's 150 mm radius.

The simulator's person (drivers/sim/targets.py) is two 65 mm legs 190 mm apart below a
torso; the header says what a user types for a person, a 150 mm target. One cylinder
fitted to the legs put the person ~140 mm beyond the truth (the point midway between the
legs); ``best`` fits two legs (tracking/body.py) when they explain the zones better.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from drivers.sim.physics import physics_preset
from drivers.sim.scenarios import make_scenario
from tracking.body import LEG_RADIUS_MM, LegsModel
from tracking.geometry import Rig
from tracking.layout import UPRIGHT
from tracking.pipeline import Pipeline

HZ = 15.0


def walk(scenario: str, seconds: float, seed: int = 1, physics: str = "fitted",
         sigmas: list[float] | None = None) -> tuple[list[float], float, Counter[str]]:
    """The pipeline over the first ``seconds`` of a scenario (8x8, dark, nominal rig):
    errors of the valid frames with the person inside, valid share, flags (and each valid
    frame's reported sigma into ``sigmas``)."""
    sc = make_scenario(scenario, seed=seed, resolution=64, lighting="dark",
                       physics=physics_preset(physics))
    pipe = Pipeline(sc.nominal_rig())
    errors: list[float] = []
    inside = 0
    flags: Counter[str] = Counter()
    for k in range(int(seconds * HZ)):
        now = k / HZ
        frames = {s: sc.scene.measure(s, 64, now, seq=k) for s in ("left", "right")}
        result = pipe.process(frames, now)
        truth = sc.scene.truth(now)
        if truth is None or truth[0] is None:
            continue
        inside += 1
        flags.update(result.flags)
        if result.valid and result.x_mm is not None and result.y_mm is not None:
            errors.append(math.hypot(result.x_mm - truth[1], result.y_mm - truth[2]))
            if sigmas is not None:
                sigmas.append(math.inf if result.sigma_mm is None else result.sigma_mm)
    return errors, len(errors) / max(inside, 1), flags


def test_walking_person_on_two_legs_is_tracked_between_the_legs() -> None:
    # One cylinder of the header's radius: 137 mm mean over these 30 s (almost all of it
    # a bias away from the sensors); two legs: 40 mean, 13 median (the first visit, close
    # to a sensor and before the rig learner has settled, is the worst).
    sigmas: list[float] = []
    errors, valid, flags = walk("walk-legs", 30.0, sigmas=sigmas)
    assert len(errors) > 100
    # The reported sigma covers what the leg model does not describe (0.91 of these frames
    # within 2 sigma; 0.87 without the legs' floor).
    assert np.mean(np.array(errors) <= 2.0 * np.array(sigmas)) >= 0.89
    assert float(np.mean(errors)) < 45.0
    assert float(np.median(errors)) < 35.0
    assert valid > 0.6
    assert flags["two_legs"] > 0.5 * len(errors)


def test_person_sized_cylinder_stays_a_cylinder() -> None:
    # The walk's 150 mm cylinder: the cylinder explains it, the legs do not win.
    errors, _valid, flags = walk("walk", 30.0)
    assert float(np.mean(errors)) < 12.0
    assert flags["two_legs"] < 0.1 * len(errors)


def test_legs_fit_finds_the_midpoint_from_the_zones_alone() -> None:
    # Noise-free frames of a person standing still (legs side by side across +y):
    # the fit started 120 mm off, from the cylinder's usual bias, finds the midpoint.
    sc = make_scenario("walk-legs", seed=3, resolution=64, lighting="dark",
                       physics=physics_preset("ideal"))
    rig = Rig.paper(resolution=64, target_radius_mm=150.0)
    model = LegsModel(rig.sensors, 64, [UPRIGHT, UPRIGHT], rig.distance_model)
    assert model.radius == LEG_RADIUS_MM
    for t in np.arange(0.0, 60.0, 0.2):
        truth = sc.scene.truth(float(t))
        if truth is not None and truth[0] is not None and 250 < truth[2] < 700:
            break
    else:
        raise AssertionError("the walk never comes inside")
    _label, tx, ty = truth
    frames = [sc.scene.measure(s, 64, float(t), seq=0) for s in ("left", "right")]
    dist = np.concatenate([f.distance_mm for f in frames]).astype(float)
    nb = np.concatenate([f.nb_target_detected for f in frames])
    # The zones that see the person: a return nearer than the frame's boards would be
    # and inside 1.2 m, in the upper half of the grid (above the floor's horizon).
    rows = (np.arange(128) % 64) // 8
    zones = np.flatnonzero((nb > 0) & (dist > 0) & (dist < 1200.0) & (rows < 4))
    assert zones.size >= 8
    fit = model.fit(zones, zones.size, dist[zones], np.full(zones.size, 5.0),
                    np.zeros(0), (tx, ty + 120.0))
    assert math.hypot(fit.x - tx, fit.y - ty) < 25.0
    assert 120.0 < 2.0 * math.hypot(*fit.half_spacing) < 300.0
