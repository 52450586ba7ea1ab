"""What the 3D scene shows: nodes created once per rig, then updated in place per snapshot.

Kept apart from the server lifecycle (``app/scene3d/server.py``) so the drawing can be read and
tested on its own. Our API is in millimetres; the scene is in metres (viser's world units),
in the ``contracts.md`` frame: origin at sensor ``left``, +x toward ``right``, +y into the
frame toward its open side, +z up. Zone directions come from ``tracking.geometry`` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import viser
import viser.transforms as vtf
from numpy.typing import NDArray

from app.service.snapshot import Snapshot
from drivers.sim.scene import MOUNT_HEIGHT_MM, frame_boxes, frame_interior_mm
from tracking.frames import ZoneFrame
from tracking.geometry import FOV_DEG, Rig, SensorPose, zone_points_mm, zone_rays_world

MM_TO_M = 1e-3

# The paper's frame as the simulator models it (drivers/sim/scene.py: three boards, open +y side,
# sensors 500 mm above the floor): the view and the simulated returns agree. The real rig's
# board sizes and mount height are not configuration, so this is a drawing, not a claim.
FLOOR_Z_MM = -MOUNT_HEIGHT_MM
TARGET_HALF_HEIGHT_MM = 150.0
"""The target is drawn over the band the sensors see (z -150..+150 mm) plus a pole down to
the floor, rather than as the simulator's full 1.5 m cylinder that would hide the frame."""

RANGE_COLOR_MAX_MM = 1500.0
"""Distances at or beyond this get the far end of the colormap (the frame's diagonal ~1.4 m)."""
INVALID_RAY_MM = 150.0
"""Length of the grey stub drawn for a zone with no valid measurement."""

GREY = np.array([150, 150, 150], dtype=np.uint8)
USED_COLOR = (220, 0, 200)
TARGET_COLOR = (255, 120, 0)
TRAIL_COLOR = (230, 60, 30)
BOARD_COLOR = (196, 160, 110)
OPEN_SIDE_COLOR = (40, 170, 80)
SENSOR_STATE_COLORS: dict[str, tuple[int, int, int]] = {
    "ok": (30, 30, 30),
    "starting": (90, 90, 200),
    "paused": (90, 90, 200),
    "retrying": (230, 150, 0),
    "failed": (220, 30, 30),
}

# Near (red) -> far (blue): our own five stops, piecewise linear in distance.
_CMAP_STOPS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
_CMAP_RGB = np.array([
    [215, 25, 28],
    [253, 174, 97],
    [230, 230, 120],
    [120, 200, 190],
    [44, 123, 182],
], dtype=np.float64)

UInt8Array = NDArray[np.uint8]
F32Array = NDArray[np.float32]


def distance_colors(distance_mm: NDArray[np.float64], valid: NDArray[np.bool_]) -> UInt8Array:
    """RGB per zone, shape (N, 3) uint8: colormap by distance, grey where not valid."""
    t = np.clip(np.asarray(distance_mm, dtype=np.float64) / RANGE_COLOR_MAX_MM, 0.0, 1.0)
    rgb = np.stack([np.interp(t, _CMAP_STOPS, _CMAP_RGB[:, c]) for c in range(3)], axis=-1)
    out = np.rint(rgb).astype(np.uint8)
    out[~np.asarray(valid, dtype=bool)] = GREY
    return out


def camera_wxyz(pose: SensorPose) -> NDArray[np.float64]:
    """Quaternion turning viser's OpenCV camera frame (+z forward, +x right, +y down) into
    the sensor's pose, so a frustum points along the sensor's optical axis."""
    rot = pose.rotation()  # columns: forward, left, up in world
    cam = np.stack([-rot[:, 1], -rot[:, 2], rot[:, 0]], axis=1)  # right, down, forward
    return np.asarray(vtf.SO3.from_matrix(cam).wxyz, dtype=np.float64)


def rig_baseline_mm(rig: Rig) -> float:
    """The baseline the frame is drawn for (the paper's 940 mm with fewer than 2 sensors)."""
    return rig.baseline_mm if len(rig.sensors) >= 2 else 940.0


def frame_centre_mm(rig: Rig) -> tuple[float, float]:
    """Middle of the space inside the boards (where the camera looks)."""
    x0, y0, x1, y1 = frame_interior_mm(rig_baseline_mm(rig))
    return (x0 + x1) / 2.0, (y0 + y1) / 2.0


@dataclass
class SensorNodes:
    """The nodes drawn for one sensor."""

    pose: SensorPose
    frustum: viser.CameraFrustumHandle
    label: viser.LabelHandle
    rays: viser.LineSegmentsHandle
    used_rays: viser.LineSegmentsHandle
    points: viser.PointCloudHandle
    origin_m: NDArray[np.float64]
    rays_world: NDArray[np.float64]


@dataclass
class SceneNodes:
    """Every per-frame node, created once per rig; updates only assign properties."""

    rig: Rig
    sensors: dict[str, SensorNodes]
    target: viser.FrameHandle
    target_body: viser.CylinderHandle
    target_pole: viser.LineSegmentsHandle
    sigma_disc: viser.CylinderHandle
    target_label: viser.LabelHandle
    trail: viser.LineSegmentsHandle
    static: list[viser.SceneNodeHandle] = field(default_factory=list)

    def remove(self) -> None:
        """Take every node of this rig out of the scene (rig change)."""
        handles: list[viser.SceneNodeHandle] = []
        for nodes in self.sensors.values():
            handles += [nodes.frustum, nodes.label, nodes.rays, nodes.used_rays, nodes.points]
        handles += [self.target_body, self.target_pole, self.sigma_disc, self.target_label,
                    self.target, self.trail, *self.static]
        for handle in handles:
            handle.remove()


def _segments(origin_m: NDArray[np.float64], ends_m: NDArray[np.float64]) -> F32Array:
    """(N, 2, 3) float32 line segments from one origin to each end point."""
    starts = np.broadcast_to(origin_m, ends_m.shape)
    return np.stack([starts, ends_m], axis=1).astype(np.float32)


def build_static(server: viser.ViserServer, rig: Rig) -> list[viser.SceneNodeHandle]:
    """Boards, open-side marker, floor grid and origin axes (nothing here changes per frame)."""
    scene = server.scene
    handles: list[viser.SceneNodeHandle] = []
    for box in frame_boxes(rig_baseline_mm(rig), MOUNT_HEIGHT_MM):
        lo, hi = np.asarray(box.lo_mm), np.asarray(box.hi_mm)
        handles.append(scene.add_box(
            f"/frame/{box.name.replace(' ', '_')}", color=BOARD_COLOR,
            dimensions=tuple((hi - lo) * MM_TO_M), position=tuple((lo + hi) / 2 * MM_TO_M)))
    x0, _, x1, y1 = frame_interior_mm(rig_baseline_mm(rig))
    z_open = -0.01  # just below the sensors' plane, across the open side
    handles.append(scene.add_line_segments(
        "/frame/open_side",
        np.array([[[x0 * MM_TO_M, y1 * MM_TO_M, z_open], [x1 * MM_TO_M, y1 * MM_TO_M, z_open]]],
                 dtype=np.float32),
        colors=OPEN_SIDE_COLOR, thickness=0.008))
    handles.append(scene.add_label(
        "/frame/open_side_label", "open side (+y)", font_screen_scale=0.8,
        anchor="top-center", position=((x0 + x1) / 2 * MM_TO_M, y1 * MM_TO_M + 0.02, z_open)))
    cx, cy = frame_centre_mm(rig)
    handles.append(scene.add_grid(
        "/floor", width=2.0, height=2.0, cell_size=0.1, section_size=0.5,
        position=(cx * MM_TO_M, cy * MM_TO_M, FLOOR_Z_MM * MM_TO_M)))
    handles.append(scene.add_frame("/origin", show_axes=True, axes_length=0.08,
                                   axes_radius=0.003))
    return handles


def build_nodes(server: viser.ViserServer, rig: Rig, trail_visible: bool = True,
                rays_visible: bool = True) -> SceneNodes:
    """Create every node for ``rig``; call again (after ``remove``) only when the rig changes."""
    scene = server.scene
    n = rig.resolution
    sensors: dict[str, SensorNodes] = {}
    for pose in rig.sensors:
        origin = pose.position_mm * MM_TO_M
        base = f"/sensors/{pose.id}"
        zeros = np.zeros((n, 2, 3), dtype=np.float32) + origin.astype(np.float32)
        sensors[pose.id] = SensorNodes(
            pose=pose,
            frustum=scene.add_camera_frustum(
                f"{base}/frustum", fov=math.radians(FOV_DEG), aspect=1.0, scale=0.08,
                thickness=0.004, color=SENSOR_STATE_COLORS["starting"],
                wxyz=camera_wxyz(pose), position=origin),
            label=scene.add_label(
                f"{base}/label", pose.id, position=origin + np.array([0.0, -0.05, 0.07]),
                anchor="bottom-center", font_screen_scale=0.9),
            rays=scene.add_line_segments(f"{base}/rays", zeros, colors=(150, 150, 150),
                                         thickness=0.003, visible=rays_visible),
            used_rays=scene.add_line_segments(f"{base}/used_rays", zeros,
                                              colors=USED_COLOR, thickness=0.006,
                                              visible=rays_visible),
            points=scene.add_point_cloud(
                f"{base}/points", points=np.tile(origin, (n, 1)).astype(np.float32),
                colors=np.tile(GREY, (n, 1)), point_size=0.02, point_shape="circle",
                precision="float32"),
            origin_m=origin,
            rays_world=zone_rays_world(pose, n),
        )
    radius_m = rig.target_radius_mm * MM_TO_M
    half_m = TARGET_HALF_HEIGHT_MM * MM_TO_M
    floor = FLOOR_Z_MM * MM_TO_M
    # Everything about the target hangs off one parent: per frame only its position moves.
    target = scene.add_frame("/target", show_axes=False, visible=False)
    return SceneNodes(
        rig=rig,
        sensors=sensors,
        target=target,
        target_body=scene.add_cylinder("/target/body", radius=radius_m, height=2 * half_m,
                                       color=TARGET_COLOR),
        target_pole=scene.add_line_segments(
            "/target/pole", np.array([[[0.0, 0.0, floor], [0.0, 0.0, -half_m]]],
                                     dtype=np.float32), colors=(90, 90, 90), thickness=0.01),
        sigma_disc=scene.add_cylinder("/target/sigma", radius=radius_m, height=0.002,
                                      color=(255, 200, 60), opacity=0.5,
                                      position=(0.0, 0.0, half_m + 0.002)),
        target_label=scene.add_label("/target/label", "", anchor="bottom-center",
                                     position=(0.0, 0.0, half_m + 0.03)),
        trail=scene.add_line_segments("/trail", np.zeros((1, 2, 3), dtype=np.float32),
                                      colors=TRAIL_COLOR, thickness=0.005, visible=False),
        static=build_static(server, rig),
    )


@dataclass
class ViewOptions:
    """What the viewer chose in the panel (view-only; never changes the service)."""

    trail_points: int = 100
    rays_visible: bool = True


def sensor_arrays(nodes: SensorNodes, frame: ZoneFrame | None, used: NDArray[np.bool_] | None,
                  rig: Rig) -> tuple[F32Array, UInt8Array, F32Array, F32Array, UInt8Array]:
    """Per-frame arrays for one sensor: ray segments and colours, used-ray segments, hit
    points and their colours. An invalid zone (or a missing frame) is a grey stub with its
    point at the stub's end, so junk distances of rejected zones never clutter the view."""
    n = rig.resolution
    origin = nodes.origin_m
    stub_ends = origin + nodes.rays_world * (INVALID_RAY_MM * MM_TO_M)
    if frame is None or frame.resolution != n:
        grey = np.tile(GREY, (n, 1))
        rays = _segments(origin, stub_ends)
        collapsed = _segments(origin, np.broadcast_to(origin, (n, 3)).copy())
        return (rays, np.repeat(grey[:, None, :], 2, axis=1), collapsed,
                np.tile(origin, (n, 1)).astype(np.float32), grey)
    valid = frame.valid_mask()
    distance = np.where(frame.distance_mm > 0, frame.distance_mm, 0.0)
    hits = zone_points_mm(nodes.pose, n, distance, rig.distance_model) * MM_TO_M
    colors = distance_colors(distance, valid)
    ends = np.where(valid[:, None], hits, stub_ends)
    rays = _segments(origin, ends)
    used_mask = valid if used is None else (np.asarray(used, dtype=bool) & valid)
    used_ends = np.where(used_mask[:, None], hits, origin)
    points = np.where(valid[:, None], hits, stub_ends)  # an invalid zone: grey, at its stub
    return (rays, np.repeat(colors[:, None, :], 2, axis=1), _segments(origin, used_ends),
            points.astype(np.float32), colors)


def trail_segments(trail_mm: tuple[tuple[float, float], ...], max_points: int,
                   z_m: float) -> F32Array | None:
    """The newest ``max_points`` trail points as (N-1, 2, 3) segments, or None if < 2."""
    if max_points < 2 or len(trail_mm) < 2:
        return None
    pts = np.asarray(trail_mm[-max_points:], dtype=np.float64) * MM_TO_M
    xyz = np.column_stack([pts, np.full(len(pts), z_m)])
    return np.stack([xyz[:-1], xyz[1:]], axis=1).astype(np.float32)


def target_text(snapshot: Snapshot) -> str:
    """The live x/y label (mm, as the API reports them)."""
    r = snapshot.result
    sigma = f" ± {r.sigma_mm:.0f}" if r.sigma_mm is not None else ""
    return f"x {r.x_mm:.0f} mm, y {r.y_mm:.0f} mm{sigma}"


def render(server: viser.ViserServer, nodes: SceneNodes, snapshot: Snapshot,
           view: ViewOptions) -> None:
    """Bring every per-frame node up to ``snapshot``: one atomic batch, properties only."""
    result = snapshot.result
    with server.atomic():
        for sensor_id, sn in nodes.sensors.items():
            frame = snapshot.frames.get(sensor_id)
            explanation = result.zones.get(sensor_id)
            used = explanation.used if explanation is not None and \
                len(explanation.reasons) == nodes.rig.resolution else None
            rays, ray_colors, used_rays, hits, hit_colors = sensor_arrays(sn, frame, used,
                                                                          nodes.rig)
            sn.rays.points = rays
            sn.rays.colors = ray_colors
            sn.used_rays.points = used_rays
            sn.rays.visible = view.rays_visible
            sn.used_rays.visible = view.rays_visible
            sn.points.points = hits
            sn.points.colors = hit_colors
            health = snapshot.health.get(sensor_id)
            state = health.state if health is not None else "starting"
            sn.frustum.color = SENSOR_STATE_COLORS.get(state, SENSOR_STATE_COLORS["failed"])
            sn.label.text = sensor_id if state == "ok" else f"{sensor_id} ({state})"
        has_target = bool(result.valid and result.x_mm is not None and result.y_mm is not None)
        if has_target:
            assert result.x_mm is not None and result.y_mm is not None
            nodes.target.position = (result.x_mm * MM_TO_M, result.y_mm * MM_TO_M, 0.0)
            nodes.sigma_disc.radius = max(result.sigma_mm or 0.0, 1.0) * MM_TO_M
            nodes.sigma_disc.visible = result.sigma_mm is not None
            nodes.target_label.text = target_text(snapshot)
        nodes.target.visible = has_target
        segments = trail_segments(snapshot.trail_mm, view.trail_points, 0.0)
        if segments is not None:
            nodes.trail.points = segments
        nodes.trail.visible = segments is not None
