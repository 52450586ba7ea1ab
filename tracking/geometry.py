"""Sensor poses and the direction every VL53L7CX zone looks at: defined here, once.

The simulator (``drivers/sim/scene.py``), the estimators, the dashboard and the 3D scene all take
zone directions from this module, so a change of convention happens in one place.

Coordinate frame (``contracts.md``): millimetres, origin at the optical centre of sensor
``left``, +x along the baseline toward ``right``, +y into the frame (toward its open side),
+z up. A pose's ``yaw_deg`` is the optical axis' direction in the x-y plane measured from +x
toward +y; ``pitch_deg`` is up-positive; ``roll_deg`` turns the sensor about its axis.

Field of view
-------------
ST gives the VL53L7CX a 90 degree diagonal field of view, square, 60 x 60 degrees
horizontally and vertically. We split it uniformly in angle: 7.5 degrees per zone at 8x8,
15 degrees at 4x4 (ST does not guarantee uniform zones; calibration absorbs the rest).

Zone order and mirroring
------------------------
Zone ``k`` of an ``N x N`` result is element ``k`` exactly as the chip reports it, row-major:
``k = row * N + col``. ST's examples print each row with its columns reversed to show the
scene as it is, so the chip's columns run right-to-left when seen from *behind* the sensor,
looking out along its optical axis (the receiver lens mirrors the image). Rows run top to
bottom. For an 8x8 sensor, seen from behind::

          sensor's left                 sensor's right
        +----+----+----+----+----+----+----+----+
  top   | 7  | 6  | 5  | 4  | 3  | 2  | 1  | 0  |   row 0, elevation +26.25 deg
        | 15 | 14 | 13 | 12 | 11 | 10 |  9 |  8 |
        |              ...                      |
 bottom | 63 | 62 | 61 | 60 | 59 | 58 | 57 | 56 |   row 7, elevation -26.25 deg
        +----+----+----+----+----+----+----+----+
          az +26.25 deg   ...   az -26.25 deg

``az`` (azimuth) is positive toward the sensor's left, i.e. toward larger yaw; for sensor
``left`` (yaw 45 deg) column 7 looks toward +y, column 0 toward +x. Verify this on a real
rig with a target in one corner of the view; ``tof-tracker calibrate`` reports residuals
that expose a wrong mirroring.

A chip that reports its columns the other way (a different lens or breakout, a driver that
prints rows reversed) is ``mirrored``: its pose says so (``SensorPose.mirrored``, the
configuration's and the recording header's ``mirrored``), and zone ``k`` then looks at
azimuth ``-az`` of the table above, before ``roll_deg`` turns the grid.
:func:`zone_rays_world` and :func:`zone_points_mm` honour it. The ``best`` estimator reads
a pose's zone directions through a :class:`tracking.layout.ZoneLayout` instead (the
pipeline turns ``mirrored`` into ``ZoneLayout(columns_reversed=True)``,
:func:`tracking.layout.header_layout`), so that the rig learner and a calibration can
change it; the paper's estimators use no zone direction.

Distance model
--------------
ST states that ``distance_mm`` is measured along the optical axis (the "adjacent side"),
so a zone with angles (az, el) that reports ``d`` puts its hit point at
``d * (1, tan(az), tan(el))`` in the sensor's (forward, left, up) frame: ``axial``, the
default. ``radial`` takes ``d`` along the zone's ray instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FOV_DEG = 60.0
"""Horizontal and vertical field of view of the VL53L7CX (square, 90 degrees diagonal)."""

RESOLUTIONS = (16, 64)
"""Zone counts the chip supports: 4x4 and 8x8."""

DistanceModel = Literal["axial", "radial"]
DISTANCE_MODELS: tuple[DistanceModel, ...] = ("axial", "radial")

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorPose:
    """Where a sensor sits and where its optical axis points (mm, degrees)."""

    id: str
    x_mm: float = 0.0
    y_mm: float = 0.0
    z_mm: float = 0.0
    yaw_deg: float = 45.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    mirrored: bool = False
    """The chip's zone columns run the other way (a mirrored image): zone ``(row, col)``
    looks where an upright chip's ``(row, N - 1 - col)`` does, before ``roll_deg``."""

    @property
    def position_mm(self) -> FloatArray:
        """Optical centre, shape (3,)."""
        return np.array([self.x_mm, self.y_mm, self.z_mm], dtype=np.float64)

    def rotation(self) -> FloatArray:
        """Rotation from the sensor frame (forward, left, up) to the world frame, (3, 3).

        Applied as roll about forward, then pitch about left (up positive), then yaw about +z.
        """
        return rotation_matrix(self.yaw_deg, self.pitch_deg, self.roll_deg)


def rotation_matrix(yaw_deg: float, pitch_deg: float, roll_deg: float) -> FloatArray:
    """Sensor (forward, left, up) to world rotation for the given angles, shape (3, 3)."""
    cy, sy = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    cp, sp = math.cos(math.radians(pitch_deg)), math.sin(math.radians(pitch_deg))
    cr, sr = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    r_yaw = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    # Pitch up-positive tilts forward (+x local) toward +z: a rotation of -pitch about +y.
    r_pitch = np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])
    r_roll = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return r_yaw @ r_pitch @ r_roll


def grid_size(resolution: int) -> int:
    """Zones per row (4 or 8) for a zone count of 16 or 64."""
    if resolution not in RESOLUTIONS:
        raise ValueError(f"resolution must be 16 (4x4) or 64 (8x8), got {resolution!r}")
    return 4 if resolution == 16 else 8


def zone_pitch_deg(resolution: int) -> float:
    """Angular size of one zone along each axis: 15 degrees at 4x4, 7.5 at 8x8."""
    return FOV_DEG / grid_size(resolution)


def zone_row_col(resolution: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Row and column of every zone index in chip order, each shape (resolution,)."""
    n = grid_size(resolution)
    k = np.arange(resolution)
    return k // n, k % n


def zone_angles_deg(resolution: int) -> tuple[FloatArray, FloatArray]:
    """Centre azimuth (left-positive) and elevation (up-positive) of each zone, degrees.

    Returns two arrays of shape (resolution,) in chip order.
    """
    pitch = zone_pitch_deg(resolution)
    row, col = zone_row_col(resolution)
    half = FOV_DEG / 2.0
    az = -half + (col + 0.5) * pitch  # column 0 is the sensor's rightmost (mirrored)
    el = half - (row + 0.5) * pitch  # row 0 is the top
    return az.astype(np.float64), el.astype(np.float64)


def local_axial_rays(az_deg: FloatArray, el_deg: FloatArray) -> FloatArray:
    """Rays ``(1, tan az, tan el)`` in the sensor frame, shape (..., 3).

    Scaled so the forward component is 1: multiplying by an axial distance gives the point.
    """
    az = np.radians(np.asarray(az_deg, dtype=np.float64))
    el = np.radians(np.asarray(el_deg, dtype=np.float64))
    return np.stack([np.ones_like(az), np.tan(az), np.tan(el)], axis=-1)


def pose_zone_angles_deg(pose: SensorPose, resolution: int) -> tuple[FloatArray, FloatArray]:
    """Like :func:`zone_angles_deg` for this pose's chip: azimuths negated when it is
    ``mirrored`` (in the sensor frame, before its roll)."""
    az, el = zone_angles_deg(resolution)
    return (-az if pose.mirrored else az), el


def zone_rays_world(pose: SensorPose, resolution: int) -> FloatArray:
    """Unit direction of every zone's centre ray in the world frame, shape (resolution, 3)
    (``pose.mirrored`` honoured)."""
    az, el = pose_zone_angles_deg(pose, resolution)
    rays = local_axial_rays(az, el)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    return rays @ pose.rotation().T


def subray_angles_deg(resolution: int, per_axis: int) -> tuple[FloatArray, FloatArray]:
    """Angles of ``per_axis**2`` sub-rays spread evenly over each zone's solid angle.

    Returns azimuth and elevation arrays of shape (resolution, per_axis**2), in degrees. The
    sub-rays sit at the centres of a ``per_axis x per_axis`` split of the zone, so their mean
    is the zone centre and together they tile the field of view without overlap.
    """
    if per_axis < 1:
        raise ValueError(f"per_axis must be at least 1, got {per_axis}")
    pitch = zone_pitch_deg(resolution)
    az_c, el_c = zone_angles_deg(resolution)
    offsets = (np.arange(per_axis) + 0.5) / per_axis - 0.5  # in units of one zone
    d_az, d_el = np.meshgrid(offsets * pitch, offsets * pitch, indexing="xy")
    az = az_c[:, None] + d_az.ravel()[None, :]
    el = el_c[:, None] + d_el.ravel()[None, :]
    return az, el


def zone_points_mm(
    pose: SensorPose,
    resolution: int,
    distance_mm: FloatArray,
    distance_model: DistanceModel = "axial",
) -> FloatArray:
    """World point each zone's reported distance puts on its centre ray, shape (resolution, 3).

    ``distance_mm`` has shape (resolution,). Under ``axial`` the distance is the forward
    component (ST's convention), under ``radial`` the length along the ray.
    ``pose.mirrored`` is honoured.
    """
    distance_mm = np.asarray(distance_mm, dtype=np.float64)
    if distance_mm.shape != (resolution,):
        raise ValueError(
            f"distance_mm has shape {distance_mm.shape}, expected ({resolution},)"
        )
    az, el = pose_zone_angles_deg(pose, resolution)
    rays = local_axial_rays(az, el)
    if distance_model == "radial":
        rays = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    elif distance_model != "axial":
        raise ValueError(f"distance_model must be 'axial' or 'radial', got {distance_model!r}")
    local = rays * distance_mm[:, None]
    return pose.position_mm + local @ pose.rotation().T


def reported_distance_mm(
    pose: SensorPose,
    points_mm: FloatArray,
    distance_model: DistanceModel = "axial",
) -> FloatArray:
    """What the chip would report for world points, shape (...,): the inverse of the above."""
    rel = np.asarray(points_mm, dtype=np.float64) - pose.position_mm
    if distance_model == "radial":
        return np.asarray(np.linalg.norm(rel, axis=-1))
    forward = pose.rotation()[:, 0]
    return np.asarray(rel @ forward)


@dataclass(frozen=True)
class Rig:
    """Everything the tracking needs to know about the hardware."""

    sensors: tuple[SensorPose, ...]
    resolution: int = 16
    target_radius_mm: float = 50.0
    distance_model: DistanceModel = "axial"

    def __post_init__(self) -> None:
        grid_size(self.resolution)
        ids = [s.id for s in self.sensors]
        if len(set(ids)) != len(ids):
            raise ValueError(f"sensor ids must be unique, got {ids}")
        if self.distance_model not in DISTANCE_MODELS:
            raise ValueError(
                f"distance_model must be 'axial' or 'radial', got {self.distance_model!r}"
            )

    def sensor(self, sensor_id: str) -> SensorPose:
        """The pose of one sensor by id (KeyError naming the known ids otherwise)."""
        for pose in self.sensors:
            if pose.id == sensor_id:
                return pose
        raise KeyError(f"no sensor {sensor_id!r}; known: {[s.id for s in self.sensors]}")

    @property
    def baseline_mm(self) -> float:
        """Distance between the first two sensors' optical centres in the x-y plane."""
        if len(self.sensors) < 2:
            return 0.0
        a, b = self.sensors[0], self.sensors[1]
        return math.hypot(b.x_mm - a.x_mm, b.y_mm - a.y_mm)

    @classmethod
    def paper(
        cls,
        baseline_mm: float = 940.0,
        resolution: int = 16,
        target_radius_mm: float = 50.0,
        distance_model: DistanceModel = "axial",
    ) -> Rig:
        """The paper's rig: ``left`` at the origin looking 45 deg, ``right`` at the baseline."""
        return cls(
            sensors=(
                SensorPose("left", 0.0, 0.0, 0.0, 45.0),
                SensorPose("right", baseline_mm, 0.0, 0.0, 135.0),
            ),
            resolution=resolution,
            target_radius_mm=target_radius_mm,
            distance_model=distance_model,
        )
