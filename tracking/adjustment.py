"""What ``best`` corrects per sensor beyond the pose in its rig.

The rig (:class:`tracking.geometry.Rig`) says where each sensor is and where it points. A real
sensor also differs in ways a pose cannot say, and :mod:`tracking.rig_learning` (from the
scene) or ``tof-tracker calibrate`` (from known spots) find them:

* ``layout``: which way the chip's zone grid runs (upside down, mirrored; field-of-view
  scale), see :mod:`tracking.layout`;
* ``excess_mm``: how far beyond the target's near surface its readings lie. A foam or
  fabric target lets the light in before it scatters back, so the chip reads it farther
  than its surface (the paper's Table 2 implies 25-65 mm on its 10 cm foam cylinder); the
  target's *effective* radius is its radius minus this;
* ``pitch_deg``: the sensor's real pitch. On a vertical surface an axial (or radial) reading
  of a zone at elevation ``el`` is ``cos(el) / cos(el + pitch)`` times what a level sensor
  reads, so the estimator multiplies the readings by the inverse and keeps its level
  (continuous) model;
* ``convention_mix``: how far the readings are from the rig's distance convention toward
  the other one (0: the rig's, 1: the other: a radial chip on an axial rig). The
  estimator multiplies a reading by ``1 + mix (q - 1)``, ``q`` the zone's
  :func:`convention_factor`;
* ``noise_factor``: the readings' real scatter over the chip's reported sigma;
* ``sigma_bias``: weak returns read long: a reading lies this many of its own reported
  ``range_sigma_mm`` beyond the surface (a pulse with a scattering tail is located later
  the fewer photons it has; the fit of the simulator to the paper's tables puts it near 4).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tracking.geometry import DistanceModel
from tracking.layout import UPRIGHT, ZoneLayout
from tracking.model import zone_cos_centre

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SensorAdjustment:
    """Corrections of one sensor (identity by default)."""

    layout: ZoneLayout = UPRIGHT
    excess_mm: float = 0.0
    pitch_deg: float = 0.0
    convention_mix: float = 0.0
    noise_factor: float = 1.0
    sigma_bias: float = 0.0

    @property
    def is_identity(self) -> bool:
        return (self.layout.is_identity and self.excess_mm == 0.0 and self.pitch_deg == 0.0
                and self.convention_mix == 0.0 and self.noise_factor == 1.0
                and self.sigma_bias == 0.0)

    def reading_scale(self, resolution: int, distance_model: DistanceModel = "axial",
                      tan_elevation: FloatArray | None = None) -> FloatArray:
        """Per chip zone, the factor that turns a reading into one of the sensor in its
        stated pose (a further ``pitch_deg`` undone) in the rig's distance convention,
        shape (Z,). ``tan_elevation``: each zone's centre ray, up over forward, in the
        stated pose's yaw-free frame (default: the layout's, an unrolled level sensor's);
        a further pitch ``p`` makes a vertical surface read ``1 / (cos p - tan(el) sin p)``
        times as far."""
        scale = np.ones(resolution)
        if self.pitch_deg != 0.0:
            if tan_elevation is None:
                tan_elevation = np.tan(np.radians(self.layout.angles_deg(resolution)[1]))
            p = math.radians(self.pitch_deg)
            scale = math.cos(p) - tan_elevation * math.sin(p)
        if self.convention_mix != 0.0:
            q = convention_factor(resolution, self.layout, distance_model)
            scale = scale * (1.0 + self.convention_mix * (q - 1.0))
        return np.asarray(scale)


def convention_factor(resolution: int, layout: ZoneLayout = UPRIGHT,
                      distance_model: DistanceModel = "axial") -> FloatArray:
    """Per chip zone, what turns a reading of the *other* distance convention into one of
    ``distance_model``: the zone's radial-to-axial factor (``int cos^3 / int cos^2`` over
    the zone, :func:`tracking.model.zone_cos_centre`) on an axial rig, its inverse on a
    radial one; shape (Z,)."""
    cos_centre = zone_cos_centre(resolution, layout.fov_scale)[layout.permutation(resolution)]
    return np.asarray(cos_centre if distance_model == "axial" else 1.0 / cos_centre)


@dataclass(frozen=True)
class RigAdjustment:
    """Per-sensor corrections by sensor id (missing ids: identity)."""

    sensors: Mapping[str, SensorAdjustment] = field(default_factory=dict)

    def of(self, sensor_id: str) -> SensorAdjustment:
        return self.sensors.get(sensor_id, IDENTITY)

    @property
    def is_identity(self) -> bool:
        return all(a.is_identity for a in self.sensors.values())


IDENTITY = SensorAdjustment()
