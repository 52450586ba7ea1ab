"""After a snapshot is published, the scene's nodes show it: positions, colours, visibility."""

from __future__ import annotations

import math

import numpy as np
import viser.transforms as vtf
from scene3d_support import wait_until
from scene3d_synth import NO_TARGET, VALID, frame, scene_snapshot, snapshot

from app.scene3d.build import GREY, INVALID_RAY_MM, SENSOR_STATE_COLORS, distance_colors
from app.scene3d.server import Scene3D
from tracking.geometry import Rig, zone_points_mm, zone_rays_world
from tracking.result import TrackResult, ZoneExplanation


def _result(x_mm: float | None, y_mm: float | None, sigma_mm: float | None = 20.0,
            zones: dict[str, ZoneExplanation] | None = None) -> TrackResult:
    if x_mm is None:
        return TrackResult.no_target(1.0, "best", zones)
    return TrackResult(t_s=1.0, estimator="best", valid=True, x_mm=x_mm, y_mm=y_mm,
                       sigma_mm=sigma_mm, zones=zones or {})


def _publish_and_wait(scene: Scene3D, snap: object) -> None:
    before = scene.rendered
    scene.publish(snap)  # type: ignore[arg-type]
    assert wait_until(lambda: scene.rendered > before and scene.render_errors == 0)


def test_target_cylinder_sits_at_the_estimate_in_metres(scene: Scene3D) -> None:
    rig = scene.nodes.rig
    _publish_and_wait(scene, snapshot(rig, {}, _result(330.0, 660.0, sigma_mm=30.0)))
    nodes = scene.nodes
    # mm -> m: (330, 660) -> (0.33, 0.66), at the sensors' height z = 0; the cylinder, the
    # sigma disc and the label hang off that one parent node.
    assert np.allclose(nodes.target.position, (0.33, 0.66, 0.0), atol=1e-6)
    assert nodes.target.visible
    assert math.isclose(nodes.target_body.radius, 0.05)  # rig target radius 50 mm
    assert math.isclose(nodes.sigma_disc.radius, 0.030)  # sigma 30 mm
    assert nodes.sigma_disc.visible
    assert nodes.target_label.text == "x 330 mm, y 660 mm ± 30"


def test_no_target_hides_target_disc_and_label(scene: Scene3D) -> None:
    rig = scene.nodes.rig
    _publish_and_wait(scene, snapshot(rig, {}, _result(500.0, 500.0)))
    assert scene.nodes.target.visible
    _publish_and_wait(scene, snapshot(rig, {}, _result(None, None), seq=2))
    nodes = scene.nodes
    assert not nodes.target.visible  # the parent: body, disc, pole and label go with it


def test_zone_colours_near_far_and_invalid_grey(scene: Scene3D) -> None:
    rig = scene.nodes.rig
    dist = np.full(16, 800.0)
    status = np.full(16, VALID)
    dist[0], dist[1] = 150.0, 1400.0  # zone 0 near, zone 1 far
    status[2] = NO_TARGET  # zone 2 saw nothing
    frames = {"left": frame("left", dist, status), "right": None}
    _publish_and_wait(scene, snapshot(rig, frames, _result(None, None)))
    colors = np.asarray(scene.nodes.sensors["left"].points.colors)
    ray_colors = np.asarray(scene.nodes.sensors["left"].rays.colors)
    assert colors.shape == (16, 3) and ray_colors.shape == (16, 2, 3)
    assert tuple(colors[2]) == tuple(GREY)
    assert tuple(ray_colors[2, 0]) == tuple(GREY) and tuple(ray_colors[2, 1]) == tuple(GREY)
    assert not np.array_equal(colors[0], colors[1])
    # Near is red-ish, far blue-ish: 150 mm is t = 0.1 of the 1500 mm range, between the
    # stops (215, 25, 28) and (253, 174, 97) at 0.4 of the way: red 215 + 0.4*38 = 230.2.
    assert tuple(colors[0]) == (230, 85, 56)
    assert colors[1][2] > colors[1][0]  # blue beats red at 1400 mm
    # The missing right sensor draws every zone grey.
    right = np.asarray(scene.nodes.sensors["right"].points.colors)
    assert (right == GREY).all()


def test_colormap_stops_worked_by_hand() -> None:
    valid = np.ones(4, dtype=bool)
    valid[3] = False
    # 0 mm -> first stop; 375 mm = 0.25 of 1500 -> second stop; 1500 and beyond -> last.
    got = distance_colors(np.array([0.0, 375.0, 3000.0, 500.0]), valid)
    assert got.tolist() == [[215, 25, 28], [253, 174, 97], [44, 123, 182], list(GREY)]


def test_rays_and_hit_points_follow_the_zone_geometry(scene: Scene3D) -> None:
    rig = scene.nodes.rig
    pose = rig.sensor("right")
    dist = np.linspace(300.0, 900.0, 16)
    status = np.full(16, VALID)
    status[5] = NO_TARGET
    used = tuple("used" if k in (6, 9) else "background" for k in range(16))
    zones = {"right": ZoneExplanation("right", used)}
    frames = {"right": frame("right", dist, status), "left": None}
    _publish_and_wait(scene, snapshot(rig, frames, _result(None, None, zones=zones)))
    sn = scene.nodes.sensors["right"]
    expected_hits = zone_points_mm(pose, 16, dist) / 1000.0
    points = np.asarray(sn.points.points)
    assert np.allclose(points[status == VALID], expected_hits[status == VALID], atol=1e-5)
    rays = np.asarray(sn.rays.points)
    assert np.allclose(rays[:, 0], (0.94, 0.0, 0.0), atol=1e-6)  # every ray starts at right
    assert np.allclose(rays[0, 1], expected_hits[0], atol=1e-5)
    # Zone 5 is invalid: a 150 mm grey stub along its own direction.
    stub = pose.position_mm / 1000 + zone_rays_world(pose, 16)[5] * INVALID_RAY_MM / 1000
    assert np.allclose(rays[5, 1], stub, atol=1e-6)
    assert np.allclose(points[5], stub, atol=1e-6)  # its point sits at the stub's end
    # Used zones 6 and 9 reach their hit points; the other used-ray segments have length 0.
    used_rays = np.asarray(sn.used_rays.points)
    lengths = np.linalg.norm(used_rays[:, 1] - used_rays[:, 0], axis=1)
    assert set(np.flatnonzero(lengths > 1e-6)) == {6, 9}
    assert np.allclose(used_rays[9, 1], expected_hits[9], atol=1e-5)


def test_frustum_points_along_the_sensor_axis(scene: Scene3D) -> None:
    # left has yaw 45: forward (cos 45, sin 45, 0); viser's camera looks along its +z and
    # has +y down, so +z must map to (0.7071, 0.7071, 0) and +y to (0, 0, -1).
    wxyz = np.asarray(scene.nodes.sensors["left"].frustum.wxyz)
    rot = vtf.SO3(wxyz)
    assert np.allclose(rot.apply(np.array([0.0, 0.0, 1.0])), (0.70711, 0.70711, 0.0), atol=1e-4)
    assert np.allclose(rot.apply(np.array([0.0, 1.0, 0.0])), (0.0, 0.0, -1.0), atol=1e-6)
    assert np.allclose(scene.nodes.sensors["right"].frustum.position, (0.94, 0.0, 0.0))
    assert math.isclose(scene.nodes.sensors["left"].frustum.fov, math.radians(60.0))


def test_sensor_health_colours_frustum_and_label(scene: Scene3D) -> None:
    rig = scene.nodes.rig
    snap = snapshot(rig, {}, _result(None, None), states={"left": "ok", "right": "failed"})
    _publish_and_wait(scene, snap)
    right, left = scene.nodes.sensors["right"], scene.nodes.sensors["left"]
    assert right.label.text == "right (failed)"
    assert tuple(right.frustum.color) == SENSOR_STATE_COLORS["failed"]
    assert left.label.text == "left"


def test_trail_follows_slider_and_rays_toggle(scene: Scene3D) -> None:
    rig = scene.nodes.rig
    trail = tuple((float(i * 10), 500.0) for i in range(50))
    _publish_and_wait(scene, scene_snapshot(rig, (400.0, 500.0), trail_mm=trail))
    segs = np.asarray(scene.nodes.trail.points)
    assert scene.nodes.trail.visible and segs.shape == (49, 2, 3)  # 50 points -> 49 segments
    assert np.allclose(segs[-1, 1, :2], (0.49, 0.5))  # newest point (490, 500) mm
    gui = scene._gui  # view-only widgets: setting them here acts like a viewer would
    gui["trail"].value = 10
    assert wait_until(lambda: np.asarray(scene.nodes.trail.points).shape == (9, 2, 3))
    gui["rays"].value = False
    assert wait_until(lambda: not scene.nodes.sensors["left"].rays.visible)
    assert not scene.nodes.sensors["right"].used_rays.visible
    assert scene.nodes.sensors["left"].points.visible  # the hit points stay
    gui["trail"].value = 0
    assert wait_until(lambda: not scene.nodes.trail.visible)


def test_latest_snapshot_wins_when_published_faster_than_drawn(scene: Scene3D) -> None:
    rig = scene.nodes.rig
    for i in range(1000):
        scene.publish(snapshot(rig, {}, _result(float(i), 500.0), seq=i))
    # The last one, (999, 500) mm, is what ends up drawn; far fewer renders than publishes.
    assert wait_until(lambda: np.allclose(scene.nodes.target.position[:2], (0.999, 0.5)))
    assert scene.published == 1000
    assert scene.rendered < 1000


def test_rig_change_rebuilds_sensor_nodes(scene: Scene3D) -> None:
    rig64 = Rig.paper(resolution=64, baseline_mm=800.0)
    scene.set_rig(rig64)
    # set_rig takes effect with the next drawn snapshot.
    _publish_and_wait(scene, scene_snapshot(rig64, (400.0, 400.0)))
    sn = scene.nodes.sensors["right"]
    assert np.asarray(sn.rays.points).shape == (64, 2, 3)
    assert np.allclose(sn.frustum.position, (0.8, 0.0, 0.0))
    assert scene.server.scene.get_handle_by_name("/sensors/right/points") is not None
