"""The simulated VL53L7CX against layouts whose readings can be worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim.motion import Still
from drivers.sim.physics import IDEAL
from drivers.sim.raycast import Box, Plane
from drivers.sim.scene import Scene, SimTarget
from tracking.frames import TargetStatus
from tracking.geometry import Rig, SensorPose, zone_angles_deg, zone_row_col

# One sensor at the origin looking along +x (yaw 0): its left (positive azimuth) is +y.
ONE = Rig((SensorPose("s", 0.0, 0.0, 0.0, 0.0),), resolution=16)


def bare_scene(*, planes=(), boxes=(), targets=(), per_axis=None, lighting="dark",
               distance_model="axial", noise=False, failures=True, seed=0) -> Scene:
    """Nothing but what the test puts there; targets stand on a floor 1.5 m down (no floor
    plane, so only the cylinder's height matters)."""
    subrays = {16: 6, 64: 4} if per_axis is None else {16: per_axis, 64: per_axis}
    return Scene(rig=ONE, planes=list(planes), boxes=list(boxes), targets=list(targets),
                 physics=IDEAL,
                 lighting=lighting, noise=noise, failures=failures, seed=seed,
                 mount_height_mm=1500.0, distance_model=distance_model,
                 subrays_per_axis=subrays)


def wall_ahead(distance_mm: float, reflectance: float = 0.88) -> Plane:
    return Plane((1.0, 0.0, 0.0), distance_mm, reflectance, "wall")


def column(x_mm: float, y_mm: float, radius_mm: float = 50.0) -> SimTarget:
    # 3 m tall from 1.5 m below the sensor: fills the vertical field of view.
    return SimTarget(Still(x_mm, y_mm, "c"), radius_mm=radius_mm, height_mm=3000.0)


@pytest.mark.parametrize("resolution", [16, 64])
@pytest.mark.parametrize("per_axis", [1, None])
def test_wall_straight_ahead_reads_its_axial_distance_in_every_zone(resolution, per_axis):
    # A wall at x = 1200 mm square to the axis: every point on it is 1200 mm along the axis,
    # so the axial model must read 1200 in all zones (ST: a flat wall reads flat), whether
    # a zone is one ray or a 6x6 / 4x4 bundle of sub-rays.
    frame = bare_scene(planes=[wall_ahead(1200.0)], per_axis=per_axis).measure(
        "s", resolution, 0.0)
    assert np.all(frame.distance_mm == 1200.0)
    assert np.all(frame.target_status == TargetStatus.VALID)
    assert np.all(frame.nb_target_detected == 1)


def test_wall_radial_model_reports_the_length_along_each_zone_ray():
    # radial = axial * |(1, tan az, tan el)|. 4x4 centre zones: az = el = 7.5 deg,
    # tan 7.5 = 0.131652 -> sqrt(1 + 2 * 0.017332) = 1.017183 -> 1017.18 -> 1017 mm.
    # Corner zones: az = el = 22.5 deg, tan = 0.414214 -> sqrt(1 + 2 * 0.171573) = 1.158941
    # -> 1159 mm. Edge zones mix 7.5 and 22.5: sqrt(1 + 0.017332 + 0.171573) = 1.090369.
    frame = bare_scene(planes=[wall_ahead(1000.0)], per_axis=1,
                       distance_model="radial").measure("s", 16, 0.0)
    expected = np.array([[1159, 1090, 1090, 1159],
                         [1090, 1017, 1017, 1090],
                         [1090, 1017, 1017, 1090],
                         [1159, 1090, 1090, 1159]], dtype=float)
    assert np.array_equal(frame.distance_mm.reshape(4, 4), expected)


def test_cylinder_on_the_optical_axis_centre_zones_hand_computed():
    # Cylinder of radius R = 50 with its axis on the optical axis at D = 500 mm. A ray along
    # the axis would meet it at D - R = 450 mm. The 8x8 centre zones (rows 3-4, cols 3-4)
    # look 3.75 deg off the axis in azimuth (and elevation, which does not matter for a
    # vertical cylinder). In the horizontal plane that ray meets the circle at
    #   t = D cos a - sqrt(R^2 - (D sin a)^2)
    #     = 500 * 0.997859 - sqrt(2500 - (500 * 0.065403)^2)
    #     = 498.929 - sqrt(2500 - 1069.39) = 498.929 - 37.824 = 461.105 mm,
    # whose component along the axis is t cos a = 461.105 * 0.997859 = 460.12 -> 460 mm.
    scene = bare_scene(targets=[column(500.0, 0.0)], per_axis=1)
    frame = scene.measure("s", 64, 0.0)
    grid = frame.distance_mm.reshape(8, 8)
    assert np.all(grid[3:5, 3:5] == 460.0)
    # Zones 2 columns out (az 11.25 deg) pass the cylinder: 500 * sin 11.25 = 97.5 > 50.
    status = frame.target_status.reshape(8, 8)
    assert np.all(status[:, [0, 1, 2, 5, 6, 7]] == TargetStatus.NO_TARGET)


def test_cylinder_on_axis_with_sub_rays_reads_just_behind_its_front_surface():
    # With 4x4 sub-rays per zone the centre zones average the curved front: every sub-ray
    # hit lies at axial distance >= D - R = 450 and the signal-weighted mean stays within
    # the single-ray value above (460) plus rounding; the four centre zones are mirror
    # images of each other, so they read the same.
    frame = bare_scene(targets=[column(500.0, 0.0)]).measure("s", 64, 0.0)
    centre = frame.distance_mm.reshape(8, 8)[3:5, 3:5]
    assert np.all(centre == centre[0, 0])
    assert 450.0 <= centre[0, 0] <= 461.0


@pytest.mark.parametrize(("az_deg", "expected_col"), [(26.25, 7), (-26.25, 0)])
def test_cylinder_at_the_fov_edge_shows_only_in_the_matching_edge_column(az_deg, expected_col):
    # tracking/geometry.py: azimuth is positive toward the sensor's left (+y here) and
    # column 0 is the sensor's rightmost, so a target at +26.25 deg (the outermost 8x8
    # column centre) must appear in column 7 only, one at -26.25 deg in column 0 only.
    # At 800 mm a 50 mm radius subtends asin(50 / 800) = 3.58 deg < 3.75 (half a column).
    a = math.radians(az_deg)
    scene = bare_scene(targets=[column(800.0 * math.cos(a), 800.0 * math.sin(a))])
    frame = scene.measure("s", 64, 0.0)
    _, col = zone_row_col(64)
    seen = frame.nb_target_detected > 0
    assert np.all(seen[col == expected_col])
    assert not np.any(seen[col != expected_col])


def test_rows_run_top_to_bottom():
    # A shelf 300 mm above the sensor, 600-1600 mm ahead: elevation atan(300 / 1600) =
    # 10.6 deg at its far edge, so with a 4x4 grid (rows at +22.5, +7.5, -7.5, -22.5 deg)
    # only row 0 (el 15-30 deg) sees it with every sub-ray; rows 2-3 look below it.
    shelf = Box((600.0, -2000.0, 300.0), (1600.0, 2000.0, 320.0), 0.88)
    frame = bare_scene(boxes=[shelf]).measure("s", 16, 0.0)
    row, _ = zone_row_col(16)
    seen = frame.nb_target_detected > 0
    assert np.all(seen[row == 0])
    assert not np.any(seen[row >= 2])
    _, el = zone_angles_deg(16)
    assert np.all(el[row == 0] > 0)


def test_strongest_and_closest_pick_different_peaks_and_never_average():
    # A thin dark post (radius 25 mm, reflectance 0.1) at 600 mm, 7.6 deg left of the axis,
    # in front of a bright wall (0.88) at 2000 mm, seen by 4x4 zone 6 (row 1, col 2: az
    # 0..15 deg). The post covers asin(25 / 605) * 2 = 4.7 deg of the zone's 15 deg width
    # (~1/3): its peak has ~20 * (0.1 / 0.88) * (1000 / 577)^2 / 3 = 2.3 kcps/SPAD, the
    # wall's the other 2/3 at 20 * (1000 / 2000)^2 * 2/3 = 3.3 kcps/SPAD. So 'closest'
    # reports the post (front at ~577 mm), 'strongest' the wall, and neither a mixture.
    post = SimTarget(Still(600.0, 80.0, "c"), radius_mm=25.0, reflectance=0.1,
                     height_mm=3000.0)
    scene = bare_scene(planes=[wall_ahead(2000.0)], targets=[post])
    closest = scene.measure("s", 16, 0.0, target_order="closest")
    strongest = scene.measure("s", 16, 0.0, target_order="strongest")
    zone = 6
    assert 570.0 <= closest.distance_mm[zone] <= 590.0
    # The post hides the middle third of the zone, so the wall's remaining sub-rays are not
    # the full bundle the flat-wall factor is tuned for: a few mm of bias, not a mixture
    # (a signal-weighted mix of the two peaks would land near 2000 - 0.4 * 1420 = 1430).
    assert 1995.0 <= strongest.distance_mm[zone] <= 2010.0
    assert strongest.signal_per_spad[zone] > closest.signal_per_spad[zone]


def test_wall_within_600mm_behind_the_target_flags_a_merged_pulse():
    # Target front at ~400 mm, wall at 900 mm: separated by 500 mm < 600 mm, ST's minimum
    # two-target separation, so the zone that sees both reports status 9.
    scene = bare_scene(planes=[wall_ahead(900.0)], targets=[column(450.0, 60.0)])
    frame = scene.measure("s", 16, 0.0, target_order="closest")
    assert frame.target_status[6] == TargetStatus.VALID_MERGED_PULSE
    far = bare_scene(planes=[wall_ahead(1500.0)], targets=[column(450.0, 60.0)])
    assert far.measure("s", 16, 0.0, target_order="closest").target_status[6] == \
        TargetStatus.VALID


def test_room_light_shortens_the_maximum_range():
    # 88 % wall at 3000 mm, one ray per zone, 4x4 centre zone (angle g to the axis with
    # cos g = 1 / sqrt(1 + 2 tan^2 7.5) = 0.98311): r = 3000 / 0.98311 = 3051.5 mm,
    # signal = 20 * cos g * (1000 / r)^2 = 2.1116 kcps/SPAD -> N_s = 18 * 2.1116 = 38.0.
    # Dark: N_b = 0.3 * 18 = 5.4, SNR = 38.0 / sqrt(43.4) = 5.77 >= 5 -> valid.
    # Room: ambient = 0.3 + 3 * 0.88 / 0.5 = 5.58 -> N_b = 100.4,
    # SNR = 38.0 / sqrt(138.4) = 3.23 < 5 -> detected, but sigma check fails (status 3).
    centre = [5, 6, 9, 10]
    dark = bare_scene(planes=[wall_ahead(3000.0)], per_axis=1).measure("s", 16, 0.0)
    room = bare_scene(planes=[wall_ahead(3000.0)], per_axis=1, lighting="room").measure(
        "s", 16, 0.0)
    assert np.all(dark.target_status[centre] == TargetStatus.VALID)
    assert np.all(room.target_status[centre] == TargetStatus.SIGMA_FAIL)
    paper = Scene.paper_rig(physics="ideal")
    ranges = {light: Scene.paper_rig(lighting=light, physics="ideal").max_range_mm(16)
              for light in ("dark", "room", "sunlight")}
    assert ranges["dark"] > ranges["room"] > ranges["sunlight"]
    assert 3300.0 < ranges["dark"] < 3700.0  # calibrated to ST's "up to 350 cm"
    assert paper.max_range_mm(64) < ranges["dark"]


def test_nothing_in_view_reports_no_target():
    frame = bare_scene().measure("s", 64, 0.0)
    assert np.all(frame.target_status == TargetStatus.NO_TARGET)
    assert np.all(frame.nb_target_detected == 0)
    assert np.all(frame.distance_mm == 0.0)


def test_paper_rig_layout_and_truth():
    # Sensors 940 mm apart inside the 1000 mm frame: side-board faces 11 mm outside them.
    scene = Scene.paper_rig(target_xy_mm=(330.0, 330.0), physics="ideal")
    assert scene.rig.baseline_mm == 940.0
    names = [b.name for b in scene.boxes]
    assert names == ["back board", "left board", "right board"]
    right = scene.boxes[2]
    assert right.lo_mm[0] == 951.0 and right.hi_mm[0] == 970.0
    assert scene.truth(3.0) == ("static", 330.0, 330.0)
    assert Scene.paper_rig(physics="ideal").truth(0.0) is None
    # The target at P1 sits on left's optical axis (yaw 45): its centre zones read it at
    # about |(330, 330)| - 50 = 416.7 mm (plus the curvature term, < 10 mm).
    frame = Scene.paper_rig((330.0, 330.0), noise=False, physics="ideal").measure("left", 16, 0.0)
    centre = frame.distance_mm.reshape(4, 4)[0:3, 1:3]
    assert np.all((centre >= 416.0) & (centre <= 427.0))


def test_documented_range_table_matches_the_model():
    # The module docstring's table of valid-range limits, recomputed.
    table = {"dark": (3.49, 2.56, 2.63, 1.93), "room": (2.37, 1.90, 1.96, 1.55),
             "sunlight": (0.94, 0.78, 0.81, 0.67)}
    for light, expected_m in table.items():
        scene = Scene.paper_rig(lighting=light, physics="ideal")
        got = (scene.max_range_mm(16), scene.max_range_mm(64),
               scene.max_range_mm(16, 0.5), scene.max_range_mm(64, 0.5))
        assert np.allclose(np.array(got) / 1000.0, expected_m, atol=0.006), (light, got)


def test_max_range_prediction_matches_measure():
    # A wall filling the view just inside / outside the predicted 4x4 dark limit for a
    # 50 % target, one ray per zone, centre zones (cos g = 0.98311, so the wall's radial
    # range there is the axial distance / 0.98311 and its incidence cosine 0.98311 too:
    # compare against the limit for reflectance 0.5 * 0.98311).
    limit = Scene.paper_rig(physics="ideal").max_range_mm(16, 0.5 * 0.98311)
    centre = [5, 6, 9, 10]
    inside = bare_scene(planes=[wall_ahead(0.97 * limit * 0.98311, 0.5)], per_axis=1)
    outside = bare_scene(planes=[wall_ahead(1.03 * limit * 0.98311, 0.5)], per_axis=1)
    assert np.all(inside.measure("s", 16, 0.0).target_status[centre] == TargetStatus.VALID)
    assert np.all(outside.measure("s", 16, 0.0).target_status[centre] != TargetStatus.VALID)


def test_pitch_tilts_the_zones_toward_the_ceiling():
    # Sensor pitched up 30 deg under a ceiling 1000 mm above it, one ray per zone. A zone
    # ray (1, tan az, tan el) in the sensor frame, scaled by the axial distance d, climbs
    # d * (sin 30 + tan(el) cos 30) (azimuth does not change height), so d = 1000 /
    # (0.5 + 0.866025 tan el): row 0 (el 22.5, tan 0.414214) 1164.5 -> 1165; row 1
    # (el 7.5, tan 0.131652) 1000 / 0.614013 = 1628.6 -> 1629; row 2 (el -7.5) 1000 /
    # 0.385987 = 2590.8 -> 2591; row 3 (el -22.5) climbs 0.5 - 0.358719 per mm: 7078.0,
    # beyond the detection limit -> no target.
    pitched = Rig((SensorPose("s", 0.0, 0.0, 0.0, 0.0, pitch_deg=30.0),), resolution=16)
    scene = Scene(physics=IDEAL,
                  rig=pitched, planes=[Plane((0.0, 0.0, 1.0), 1000.0, 0.88)], boxes=[],
                  targets=[], noise=False, subrays_per_axis={16: 1, 64: 1})
    frame = scene.measure("s", 16, 0.0)
    grid = frame.distance_mm.reshape(4, 4)
    assert np.all(grid[0] == 1165.0) and np.all(grid[1] == 1629.0)
    assert np.all(grid[2] == 2591.0)
    assert np.all(frame.nb_target_detected.reshape(4, 4)[3] == 0)


def test_roll_180_turns_the_grid_upside_down_and_mirrors_it():
    # Rolled 180 deg about its axis the sensor's left is world -y and its top is world -z:
    # the post that showed in column 7 at yaw 0 (az +26.25 deg, world +y) now shows in
    # column 0.
    a = math.radians(26.25)
    rolled = Rig((SensorPose("s", 0.0, 0.0, 0.0, 0.0, roll_deg=180.0),), resolution=64)
    scene = Scene(physics=IDEAL,
                  rig=rolled, planes=[], boxes=[], targets=[column(800.0 * math.cos(a),
                                                                   800.0 * math.sin(a))],
                  noise=False, mount_height_mm=1500.0)
    seen = scene.measure("s", 64, 0.0).nb_target_detected > 0
    _, col = zone_row_col(64)
    assert np.all(seen[col == 0]) and not np.any(seen[col != 0])


def test_sensor_error_shifts_range_and_turns_the_real_pose():
    from drivers.sim.scene import SensorError

    # Range: 1000 mm wall, scale 1.01 and offset +10 -> 1000 * 1.01 + 10 = 1020 mm.
    ranged = Scene(physics=IDEAL, rig=ONE, planes=[wall_ahead(1000.0)], boxes=[], targets=[],
                   noise=False, subrays_per_axis={16: 1, 64: 1},
                   sensor_errors={"s": SensorError(range_offset_mm=10.0, range_scale=1.01)})
    assert np.all(ranged.measure("s", 16, 0.0).distance_mm == 1020.0)
    # Pose: a post on the nominal axis at 800 mm straddles 8x8 columns 3 and 4 (az -3.75
    # and +3.75, the post spans +-3.58 deg). Really turned 3.75 deg to the left, the sensor
    # sees it at az -3.75: column 3 only. The nominal rig (what the header says) is unchanged.
    post = [column(800.0, 0.0)]
    nominal = bare_scene(targets=post)
    turned = Scene(physics=IDEAL, rig=ONE, planes=[], boxes=[], targets=post, noise=False,
                   mount_height_mm=1500.0, sensor_errors={"s": SensorError(yaw_deg=3.75)})
    _, col = zone_row_col(64)
    seen_nominal = nominal.measure("s", 64, 0.0).nb_target_detected > 0
    seen_turned = turned.measure("s", 64, 0.0).nb_target_detected > 0
    assert set(col[seen_nominal]) == {3, 4}
    assert set(col[seen_turned]) == {3}
    assert turned.rig.sensor("s").yaw_deg == 0.0 and turned.true_pose("s").yaw_deg == 3.75
    with pytest.raises(ValueError, match="sensor_errors for unknown sensors"):
        Scene(rig=ONE, planes=[], boxes=[], targets=[], sensor_errors={"x": SensorError()})
