"""Noise, failures and seeding of the simulated sensor."""

from __future__ import annotations

import numpy as np

from drivers.sim.physics import IDEAL
from drivers.sim.raycast import Plane
from drivers.sim.scenarios import make_scenario
from drivers.sim.scene import Scene
from tracking.frames import TargetStatus
from tracking.geometry import Rig, SensorPose

ONE = Rig((SensorPose("s", 0.0, 0.0, 0.0, 0.0),), resolution=16)


def wall_scene(distance_mm: float, lighting: str = "dark", *, failures: bool = False,
               seed: int = 0) -> Scene:
    return Scene(rig=ONE, planes=[Plane((1.0, 0.0, 0.0), distance_mm, 0.5)], boxes=[],
                 physics=IDEAL,
                 targets=[], lighting=lighting, seed=seed, noise=True, failures=failures)  # type: ignore[arg-type]


def frames_of(scene: Scene, resolution: int, n: int, sensor: str = "s"):
    return [scene.measure(sensor, resolution, k / 15.0) for k in range(n)]


def test_same_seed_same_frames_in_any_call_order():
    scene_a = Scene.paper_rig((660.0, 330.0), lighting="room", seed=7)
    scene_b = Scene.paper_rig((660.0, 330.0), lighting="room", seed=7)
    times = [0.0, 1 / 15, 2 / 15, 5.0]
    forward = [scene_a.measure("right", 64, t) for t in times]
    backward = [scene_b.measure("right", 64, t) for t in reversed(times)][::-1]
    scene_b.measure("left", 64, 0.0)  # interleaving another sensor changes nothing
    again = scene_b.measure("right", 64, times[1])
    for a, b in zip(forward, backward, strict=True):
        assert np.array_equal(a.distance_mm, b.distance_mm)
        assert np.array_equal(a.signal_per_spad, b.signal_per_spad)
        assert np.array_equal(a.target_status, b.target_status)
    assert np.array_equal(again.distance_mm, forward[1].distance_mm)


def test_different_seed_or_time_gives_different_noise():
    a = Scene.paper_rig((330.0, 330.0), seed=1).measure("left", 16, 1.0)
    b = Scene.paper_rig((330.0, 330.0), seed=2).measure("left", 16, 1.0)
    c = Scene.paper_rig((330.0, 330.0), seed=1).measure("left", 16, 1.0 + 1 / 15)
    assert not np.array_equal(a.distance_mm, b.distance_mm)
    assert not np.array_equal(a.distance_mm, c.distance_mm)


def test_noise_free_scene_is_exactly_repeatable():
    scene = Scene.paper_rig((330.0, 330.0), noise=False)
    a, b = scene.measure("left", 64, 0.0), scene.measure("left", 64, 3.0)
    assert np.array_equal(a.distance_mm, b.distance_mm)


def test_reported_sigma_is_the_sigma_applied():
    # 500 frames of a 50 % wall at 1500 mm in room light, failures off: each zone's sample
    # std must match its reported range_sigma_mm within 15 % (the std of a std estimate
    # from 500 samples is 1 / sqrt(2 * 499) = 3.2 %, so 15 % is a ~5 sigma bound), and the
    # mean must sit on the wall (bias below 3 sigma / sqrt(500) + 0.5 mm of rounding).
    scene = wall_scene(1500.0, "room")
    frames = frames_of(scene, 16, 500)
    dist = np.array([f.distance_mm for f in frames])
    sigma = np.array([f.range_sigma_mm for f in frames])
    valid = np.array([f.valid_mask() for f in frames])
    assert valid.all()
    reported = sigma.mean(axis=0)
    assert np.all(reported > 3.0)  # a real noise level, not a rounding artefact
    measured = dist.std(axis=0)
    ratio = measured / reported
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio
    bias = np.abs(dist.mean(axis=0) - 1500.0)
    assert np.all(bias < 3 * reported / np.sqrt(500) + 0.5), bias


def test_noise_grows_with_distance_and_with_ambient_light():
    # Centre zone, 50 % wall: signal ~ 20 * (0.5 / 0.88) * cos^3 g / (r / 1 m)^2 kcps/SPAD.
    # At 1500 mm N_s ~ 18 * 4.8 = 86: dark SNR 86 / sqrt(86 + 5.4) = 9.0 (sigma ~7 mm), room
    # (ambient 3.3 kcps -> N_b = 59) SNR 86 / sqrt(145) = 7.1 (sigma ~9 mm), ratio ~1.27.
    # At 600 mm the signal is 6.25x stronger: dark sigma ~2.9 mm.
    near = wall_scene(600.0).measure("s", 16, 0.0).range_sigma_mm
    far = wall_scene(1500.0).measure("s", 16, 0.0).range_sigma_mm
    far_room = wall_scene(1500.0, "room").measure("s", 16, 0.0).range_sigma_mm
    assert near is not None and far is not None and far_room is not None
    assert np.all(far > 1.5 * near)
    assert np.all(far_room > 1.15 * far)


def test_failures_drop_zones_and_add_outliers_at_the_stated_rates():
    # Sunlight preset: drop 2 %, outlier 1 % per zone. A 50 % wall at 600 mm is valid in
    # every zone without failures; over 300 frames x 16 zones = 4800 zone readings we
    # expect 96 drops (binomial std 9.7) and ~48 outliers (std 6.9; a few fall on drops).
    scene = wall_scene(600.0, "sunlight", failures=True)
    frames = frames_of(scene, 16, 300)
    status = np.array([f.target_status for f in frames])
    dist = np.array([f.distance_mm for f in frames])
    dropped = int(np.sum(status == TargetStatus.NO_TARGET))
    assert 60 <= dropped <= 135
    valid = status == TargetStatus.VALID
    sigma = np.array([f.range_sigma_mm for f in frames])
    outliers = int(np.sum(valid & (np.abs(dist - 600.0) > 8 * sigma)))
    assert 25 <= outliers <= 75


def test_paper_scenario_timeline_follows_table_2_order():
    scen = make_scenario("paper-dark", resolution=16, ranging_hz=15)
    assert scen.duration_s == 45.0
    assert scen.scene.truth(2.0) is None
    assert scen.scene.truth(5.0) == ("P1", 330.0, 330.0)
    assert scen.scene.truth(16.0) == ("P2", 660.0, 330.0)
    assert scen.scene.truth(26.0) == ("P3", 660.0, 660.0)
    assert scen.scene.truth(44.9) == ("P4", 330.0, 660.0)


def test_walk_enters_through_the_open_side_at_walking_speed():
    scen = make_scenario("walk", seed=3)
    path = scen.scene.targets[0].trajectory
    times = np.arange(0.0, scen.duration_s, 0.1)
    where = [path.at(t) for t in times]
    xy = np.array([(w[1], w[2]) for w in where if w is not None])
    speeds = np.hypot(*np.diff(xy, axis=0).T) / 0.1
    assert speeds.max() <= 1000.0 + 1e-6  # never faster than 1 m/s
    labelled = [w for w in where if w is not None and w[0] is not None]
    outside = [w for w in where if w is not None and w[0] is None]
    assert labelled and outside  # it is inside the frame some of the time, outside some
    assert all(w[2] > 975.0 or w[1] < -11.0 or w[1] > 951.0 for w in outside)
    # Every entry into the frame crosses y = 975, the open side.
    inside = np.array([w is not None and w[0] is not None for w in where])
    entries = np.flatnonzero(inside[1:] & ~inside[:-1]) + 1
    assert len(entries) >= 2
    for i in entries:
        assert where[i - 1] is not None and where[i - 1][2] > 900.0
