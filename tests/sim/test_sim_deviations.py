"""Deviations the estimator is never told: each one does to the frames what it says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim.motion import Still, Waypoints
from drivers.sim.physics import IDEAL
from drivers.sim.raycast import Plane
from drivers.sim.scene import Scene, SensorError, SimTarget
from drivers.sim.targets import LEG_RADIUS_MM, LEG_SPACING_MM, TORSO_RADIUS_MM
from tracking.geometry import Rig, SensorPose

ONE = Rig((SensorPose("s", 0.0, 0.0, 0.0, 0.0),), resolution=16)


def scene_of(*, planes=(), targets=(), error: SensorError | None = None, per_axis=1,
             physics=IDEAL, noise=False, distance_model=None, seed=0) -> Scene:
    """One sensor looking along +x, nothing but what the test puts there, no floor."""
    return Scene(rig=ONE, planes=list(planes), boxes=[], targets=list(targets), noise=noise,
                 failures=False, seed=seed, mount_height_mm=1500.0,
                 subrays_per_axis={16: per_axis, 64: per_axis}, physics=physics,
                 distance_model=distance_model,
                 sensor_errors={} if error is None else {"s": error})


def wall(distance_mm: float) -> Plane:
    return Plane((1.0, 0.0, 0.0), distance_mm, 0.88, "wall")


def column(x_mm: float, y_mm: float, **kwargs) -> SimTarget:
    # 3 m tall from 1.5 m below the sensor: symmetric about the sensor's level.
    return SimTarget(Still(x_mm, y_mm, "c"), height_mm=3000.0, **kwargs)


def test_target_excess_reads_the_target_farther_but_not_the_wall():
    # Column of radius 100 mm on the axis at 500 mm, one ray per zone: 4x4 zones 5, 6, 9, 10
    # look 7.5 deg off in azimuth (asin(100 / 500) = 11.5 deg > 7.5) and see it. A 40 mm
    # excess adds 40 mm to the radial range, i.e. 40 * factor in the axial reading, factor =
    # cos of the zone ray's angle to the axis = 1 / sqrt(1 + 2 tan^2 7.5) = 0.98311 -> +39.3
    # mm (+-1 for rounding). The wall behind reads the same with and without the excess.
    plain = scene_of(planes=[wall(2000.0)], targets=[column(500.0, 0.0, radius_mm=100.0)])
    soaked = scene_of(planes=[wall(2000.0)],
                      targets=[column(500.0, 0.0, radius_mm=100.0, excess_mm=40.0)])
    a, b = plain.measure("s", 16, 0.0), soaked.measure("s", 16, 0.0)
    centre = [5, 6, 9, 10]
    assert np.all(np.abs(b.distance_mm[centre] - a.distance_mm[centre] - 39.3) <= 1.0)
    edge = [0, 3, 12, 15]  # the corner zones see only the wall
    assert np.array_equal(a.distance_mm[edge], b.distance_mm[edge])
    # The physics' default excess applies to targets that do not set their own.
    default = scene_of(planes=[wall(2000.0)], targets=[column(500.0, 0.0, radius_mm=100.0)],
                       physics=IDEAL.replace(target_excess_mm=40.0))
    assert np.array_equal(default.measure("s", 16, 0.0).distance_mm, b.distance_mm)


def test_distance_conventions_on_a_flat_wall():
    # Wall at 1000 mm square to the axis, one ray per zone, 4x4 corner zone (az = el = 22.5):
    # the ray's angle g to the axis has cos g = 1 / sqrt(1 + 2 tan^2 22.5) = 0.862856, so the
    # radial range is 1158.94. axial reads 1000; radial 1159; axial-l5cx converts with the
    # L5CX's angle (az = el = 16.875: cos = 1 / sqrt(1 + 2 tan^2 16.875) = 0.919003):
    # 1158.94 * 0.919003 = 1065.07 -> 1065.
    readings = {model: scene_of(planes=[wall(1000.0)], distance_model=model).measure(
        "s", 16, 0.0).distance_mm[0] for model in ("axial", "radial", "axial-l5cx")}
    assert readings == {"axial": 1000.0, "radial": 1159.0, "axial-l5cx": 1065.0}


def test_a_narrower_field_of_view_turns_every_zone_toward_the_axis():
    # fov 50 instead of 60: corner zone at az = el = 22.5 * 50 / 60 = 18.75 deg, tan 0.339454,
    # radial range to the wall at 1000 mm = 1000 * sqrt(1 + 2 * 0.339454^2) = 1109.26.
    narrow = scene_of(planes=[wall(1000.0)], distance_model="radial",
                      error=SensorError(fov_deg=50.0))
    assert narrow.measure("s", 16, 0.0).distance_mm[0] == 1109.0
    wide = scene_of(planes=[wall(1000.0)], distance_model="radial",
                    physics=IDEAL.replace(fov_deg=50.0))
    assert wide.measure("s", 16, 0.0).distance_mm[0] == 1109.0


@pytest.mark.parametrize("resolution", [16, 64])
def test_mirrored_reverses_the_columns_and_upside_down_turns_the_grid(resolution):
    # An off-axis column (to the sensor's left and ahead) in a scene symmetric about the
    # sensor's level: a mirrored zone order is the nominal grid with its columns reversed;
    # a sensor rolled by 180 deg (upside down) sees it with rows and columns reversed.
    n = 4 if resolution == 16 else 8
    targets = [column(700.0, 180.0)]
    nominal = scene_of(targets=targets, per_axis=4).measure("s", resolution, 0.0)
    mirrored = scene_of(targets=targets, per_axis=4,
                        error=SensorError(mirrored=True)).measure("s", resolution, 0.0)
    flipped = scene_of(targets=targets, per_axis=4,
                       error=SensorError(roll_deg=180.0)).measure("s", resolution, 0.0)
    grid = nominal.distance_mm.reshape(n, n)
    assert grid.any()
    assert np.array_equal(mirrored.distance_mm.reshape(n, n), grid[:, ::-1])
    assert np.allclose(flipped.distance_mm.reshape(n, n), grid[::-1, ::-1], atol=1.0)


@pytest.mark.parametrize(("y_mm", "zone"), [(-404.0, 12), (-130.0, 9), (130.0, 6), (404.0, 3)])
def test_a_bracket_rolled_45_degrees_levels_the_anti_diagonal(y_mm, zone):
    # A short post (100 mm tall, centred on the sensor's level) 700 mm ahead at azimuth
    # atan(404 / 700) = 30 deg or atan(130 / 700) = 10.5 deg, right (-y) or left. Rolled by
    # -45 deg, the anti-diagonal zones (12, 9, 6, 3: az = el, centres at -22.5, -7.5, 7.5,
    # 22.5) turn level, at azimuths -+atan(sqrt(2) tan 22.5) = 30.4 and -+atan(sqrt(2) tan
    # 7.5) = 10.5 deg, zone 12 rightmost. Upright, zones 12 and 3 look 15-30 deg down and up
    # and miss the post.
    post = SimTarget(Still(700.0, y_mm, "post"), radius_mm=30.0, height_mm=100.0)
    kwargs = {"targets": [post], "per_axis": 6}
    upright = scene_of(**kwargs)
    upright.mount_height_mm = 50.0  # the post stands on a (plane-less) floor 50 mm down
    rolled = scene_of(error=SensorError(roll_deg=-45.0), **kwargs)
    rolled.mount_height_mm = 50.0
    seen = rolled.measure("s", 16, 0.0).nb_target_detected
    assert seen[zone] == 1 and seen.sum() == 1
    if zone in (12, 3):
        assert upright.measure("s", 16, 0.0).nb_target_detected[zone] == 0


def test_zone_bias_is_fixed_per_zone_and_has_the_given_spread():
    error = SensorError(zone_bias_mm=5.0, zone_bias_seed=3)
    plain = scene_of(planes=[wall(1500.0)], per_axis=2).measure("s", 64, 0.0)
    biased = scene_of(planes=[wall(1500.0)], per_axis=2, error=error)
    one, two = biased.measure("s", 64, 0.0), biased.measure("s", 64, 1.0)
    bias = one.distance_mm - plain.distance_mm
    assert np.array_equal(one.distance_mm, two.distance_mm)  # noise-free: fixed, not noise
    assert 3.5 <= np.std(bias) <= 6.5 and abs(np.mean(bias)) < 2.5  # 64 draws of sigma 5
    np.testing.assert_allclose(bias, np.rint(error.zone_bias(64) + plain.distance_mm)
                               - plain.distance_mm, atol=0.0)


def test_noise_scale_makes_the_noise_larger_than_the_reported_sigma():
    # 300 noisy frames of a wall at 1500 mm: the spread of each zone's readings over the
    # frames, divided by its reported sigma, is about the noise scale (1 without it).
    def ratio(scale: float) -> float:
        scene = scene_of(planes=[wall(1500.0)], per_axis=2, noise=True, seed=5,
                         error=SensorError(noise_scale=scale))
        frames = [scene.measure("s", 16, k / 15.0) for k in range(300)]
        dist = np.array([f.distance_mm for f in frames])
        sigma = np.array([f.range_sigma_mm for f in frames]).mean(axis=0)
        return float(np.median(dist.std(axis=0) / sigma))

    assert 0.85 <= ratio(1.0) <= 1.15
    assert 2.3 <= ratio(2.5) <= 2.7


def test_a_person_is_two_legs_below_a_torso_and_the_legs_swing_while_walking():
    still = SimTarget(Still(500.0, 600.0, "p"), shape="person")
    legs_and_torso = still.cylinders(0.0, -500.0, 0.0)
    assert len(legs_and_torso) == 3
    left, right, torso = legs_and_torso
    # Standing still the person faces +y: legs side by side along x, the spacing apart.
    assert (left.y_mm, right.y_mm) == (600.0, 600.0)
    assert abs(left.x_mm - right.x_mm) == pytest.approx(LEG_SPACING_MM)
    assert left.radius_mm == LEG_RADIUS_MM and torso.radius_mm == TORSO_RADIUS_MM
    assert left.z_hi_mm == torso.z_lo_mm and left.z_lo_mm == -500.0
    # Walking along +x at 1 m/s: legs side by side along y, swinging along x by up to 160 mm.
    walker = SimTarget(Waypoints((0.0, 10.0), (0.0, 10000.0), (500.0, 500.0)), shape="person")
    swings = []
    for t in np.arange(1.0, 3.0, 0.05):
        a, b, body = walker.cylinders(float(t), -500.0, 0.0)
        assert abs(abs(a.y_mm - b.y_mm) - LEG_SPACING_MM) < 1e-6
        assert math.isclose((a.x_mm + b.x_mm) / 2, body.x_mm, abs_tol=1e-6)
        swings.append(abs(a.x_mm - body.x_mm))
    assert 150.0 <= max(swings) <= 160.0


def test_a_person_reads_at_the_legs_not_at_a_wide_cylinder():
    # A person 900 mm ahead facing the sensor (walking toward it); at the sensor's level
    # (500 mm above the floor) the 8x8 zones just below level see the legs: 190 mm apart,
    # 65 mm radius, so the nearest reading is about 900 - 65 = 835 mm, not the 750 mm a
    # 150 mm cylinder would give.
    walker = SimTarget(Waypoints((0.0, 10.0), (1900.0, -100.0), (0.0, 0.0)), shape="person")
    person = scene_of(targets=[walker], per_axis=4)
    person.mount_height_mm = 500.0
    row = person.measure("s", 64, 5.0).distance_mm.reshape(8, 8)[4]
    seen = row[row > 0]
    assert seen.size >= 2 and 830.0 <= seen.min() <= 860.0
