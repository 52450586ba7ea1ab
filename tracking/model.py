"""Forward model: what each zone reports when a vertical cylinder stands at (x, y).

The estimator ``best`` inverts this. A zone's return is the sum of the light of many
directions inside its cone; we sample the cone with ``per_axis x per_axis`` sub-rays
(:func:`tracking.geometry.subray_angles_deg`). For each sub-ray that meets the cylinder's
side at radial range ``t`` with incidence angle ``i``, the returned signal is proportional to
``cos(i) / t^2`` (a Lambertian surface at range ``t``; the reflectance is the same all over
the cylinder, so it cancels). The chip merges returns closer than its pulse length into one
histogram peak whose range is the signal-weighted mean of their ranges::

    r_zone = sum(w_s * t_s) / sum(w_s),   w_s = cos(i_s) / t_s^2

and reports, under the ``axial`` distance model, ``d = r_zone * k_zone`` where ``k_zone`` is
the cosine factor that makes a flat wall square to the axis read its distance in every zone
(ST: the distance is "the adjacent side"); it is close to the cosine of the angle between the
zone's centre ray and the optical axis (``radial``: ``d = r_zone``).

A sub-ray passing at horizontal distance ``m`` from the axis meets the side when ``m < R``,
with ``cos(i) = |u_xy| * sqrt(1 - (m/R)^2)``: the weight falls continuously to 0 at the
silhouette, so the predicted distance changes continuously as sub-rays enter or leave the
cylinder and Gauss-Newton sees a smooth cost. The cylinder is taken as infinitely tall
(targets are taller than anything the sensors see above them); an optional floor plane
blocks sub-rays that reach it first.

The sampled model still ripples by a millimetre or more as sub-ray columns cross the
silhouette (its weight has a square-root edge). :mod:`tracking.cone` integrates the same
quantity continuously over each zone, for sensors in any roll and pitch, as a real chip
does: it is what the estimator ``best`` fits, and it does not depend on how any simulator
samples its cones. :class:`ZoneModel` / :func:`zone_returns` remain for a known floor,
calibration, and as the definition the continuous model is tested against.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from tracking.geometry import (
    DistanceModel,
    SensorPose,
    grid_size,
    local_axial_rays,
    subray_angles_deg,
    zone_angles_deg,
    zone_pitch_deg,
)
from tracking.layout import UPRIGHT, ZoneLayout

FloatArray = NDArray[np.float64]

SUBRAYS_PER_AXIS = {16: 6, 64: 4}
"""Sub-rays per zone axis of the *sampled* model: 2.5 degrees apart at 4x4, 1.875 at 8x8,
so a 100 mm cylinder (2.9 degrees wide at 2 m) always meets some. It is a quadrature of the
cone's integral with a millimetre ripple as sub-rays cross the cylinder's edge; calibration
and a known floor use it, the estimator fits :mod:`tracking.cone`."""


def default_subrays_per_axis(resolution: int) -> int:
    """Sub-ray sampling per zone axis for a zone count of 16 or 64."""
    grid_size(resolution)
    return SUBRAYS_PER_AXIS[resolution]


@dataclass(frozen=True, eq=False)
class ZoneModel:
    """Precomputed sub-ray geometry of a set of zones (world frame), possibly of several
    sensors.

    Sub-rays that share a horizontal direction (every sub-ray column of a level sensor) are
    one *column* here: against a vertical cylinder they differ only by the factor
    ``n = |u_xy|`` of their elevation, so a column's sums need one intersection. Shapes:
    ``origin_xy`` (Z, 2); ``e_xy`` (Z, C, 2) unit horizontal directions; ``a`` and ``b``
    (Z, C) the column's sums of ``n^3`` and ``n^2``; ``cos_centre`` (Z,); ``floor_h`` (Z, C)
    horizontal distance at which the floor blocks the column (inf: never).

    Per sub-ray, with ``t_h`` the horizontal range to the surface and ``half`` the
    half-chord: ``t = t_h / n``, ``cos(i) = n * half / R``, so ``w = cos(i)/t^2 =
    n^3 half / (R t_h^2)`` and ``w t = n^2 half / (R t_h)``.
    """

    origin_xy: FloatArray
    e_xy: FloatArray
    a: FloatArray
    b: FloatArray
    cos_centre: FloatArray
    floor_h: FloatArray

    @classmethod
    def build(cls, pose: SensorPose, resolution: int,
              per_axis: int | None = None,
              floor_z_mm: float | None = None,
              layout: ZoneLayout = UPRIGHT, columns: bool = True) -> ZoneModel:
        """All zones of one sensor; ``floor_z_mm`` (world z of the floor) blocks rays below;
        ``layout`` says which way the chip's grid runs (:mod:`tracking.layout`);
        ``columns=False`` keeps every sub-ray even for a level sensor (so that it can be
        joined with a tilted sensor's model)."""
        p = per_axis or default_subrays_per_axis(resolution)
        az, el = subray_angles_deg(resolution, p)  # (Z, S), S = p * p, azimuth fastest
        if not layout.is_identity:
            perm = layout.permutation(resolution)
            az, el = az[perm] * layout.fov_scale, el[perm] * layout.fov_scale
        local = local_axial_rays(az, el)
        local /= np.linalg.norm(local, axis=-1, keepdims=True)
        dirs = local @ pose.rotation().T
        # Radial -> axial factor: ST says a flat wall square to the axis reads the same
        # distance D in every zone. On it a sub-ray at angle g to the axis has r = D / cos g
        # and weight cos g / r^2 ~ cos^3 g, so the peak is at D * sum(cos^2) / sum(cos^3):
        # the factor that gives back D is sum(cos^3) / sum(cos^2) (the zone-centre cosine
        # in the limit of one sub-ray).
        cos_g = local[..., 0]
        cos_centre = np.sum(cos_g**3, axis=1) / np.sum(cos_g**2, axis=1)
        n = np.linalg.norm(dirs[..., :2], axis=-1)  # (Z, S)
        e = dirs[..., :2] / n[..., None]
        floor_h = np.full(n.shape, np.inf)
        if floor_z_mm is not None:
            dz = dirs[..., 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (floor_z_mm - pose.z_mm) / dz
            floor_h = np.where((dz < -1e-9) & (t > 0), t * n, np.inf)
        level = columns and pose.pitch_deg == 0.0 and pose.roll_deg == 0.0 \
            and floor_z_mm is None
        if level:  # sub-rays of one azimuth share their horizontal direction
            z = resolution
            e = e.reshape(z, p, p, 2)[:, 0]
            a = (n**3).reshape(z, p, p).sum(axis=1)
            b = (n**2).reshape(z, p, p).sum(axis=1)
            floor_h = np.full(a.shape, np.inf)
        else:
            a, b = n**3, n**2
        origin = np.broadcast_to(pose.position_mm[:2], (resolution, 2)).copy()
        return cls(origin, np.ascontiguousarray(e), a, b, cos_centre, floor_h)

    def subset(self, zones: NDArray[np.intp]) -> ZoneModel:
        """The same model restricted to some zones (the estimator's hot loop)."""
        return ZoneModel(self.origin_xy[zones], self.e_xy[zones], self.a[zones],
                         self.b[zones], self.cos_centre[zones], self.floor_h[zones])

    @classmethod
    def concat(cls, parts: list[ZoneModel]) -> ZoneModel:
        """Zones of several models in one (one vectorised pass for both sensors)."""
        cols = max(p.a.shape[1] for p in parts)
        if any(p.a.shape[1] != cols for p in parts):
            raise ValueError("cannot join zone models with different sub-ray layouts")
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                     ("origin_xy", "e_xy", "a", "b", "cos_centre", "floor_h")))

    @property
    def size(self) -> int:
        return int(self.cos_centre.shape[0])


def zone_returns(model: ZoneModel, centres_xy_mm: FloatArray, radius_mm: float,
                 distance_model: DistanceModel = "axial"
                 ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Predicted reported distance and relative signal of every zone of ``model``.

    Parameters
    ----------
    centres_xy_mm : ndarray, shape (K, 2)
        Candidate cylinder axes.

    Returns
    -------
    distance_mm : ndarray, shape (K, Z)
        What each zone would report (nan where no sub-ray meets the cylinder).
    signal : ndarray, shape (K, Z)
        Sum of sub-ray weights ``cos(i)/t^2`` times 1e6 (0 where nothing is hit).
    miss_mm : ndarray, shape (K, Z)
        How far outside the cylinder the zone's closest forward sub-ray passes (0 when hit):
        lets a fit pull toward zones that see the target but the guess does not reach.
    depth_mm : ndarray, shape (K, Z)
        How deep inside the cylinder the zone's most central sub-ray passes (0 when none
        does): lets a fit push away from zones that report no target.
    """
    c = np.asarray(centres_xy_mm, dtype=np.float64)
    oc = model.origin_xy[None, :, None, :] - c[:, None, None, :]  # (K, Z, 1, 2)
    ox, oy = oc[..., 0], oc[..., 1]
    proj = model.e_xy[None, ..., 0] * ox + model.e_xy[None, ..., 1] * oy  # e . (o - c)
    miss2 = ox * ox + oy * oy - proj * proj  # squared horizontal miss distance
    r2 = radius_mm * radius_mm
    half = np.sqrt(np.maximum(r2 - miss2, 0.0))  # half-chord
    t_h = -proj - half  # horizontal range to the near surface
    hit = (miss2 < r2) & (t_h > 0) & (t_h < model.floor_h[None])
    inv_t = np.where(hit, 1.0 / np.where(hit, t_h, 1.0), 0.0)
    hw = half * inv_t
    sw = (hw * inv_t * model.a[None]).sum(axis=-1)  # R * sum(w)
    swt = (hw * model.b[None]).sum(axis=-1)  # R * sum(w t)
    found = sw > 0
    r_zone = swt / np.where(found, sw, 1.0)
    if distance_model == "axial":
        r_zone = r_zone * model.cos_centre[None]
    forward_miss = np.where(proj < 0, miss2, np.inf).min(axis=-1)
    miss = np.where(found, 0.0, np.sqrt(np.clip(forward_miss, 0.0, 1e12)) - radius_mm)
    depth = np.where(hit, radius_mm - np.sqrt(np.maximum(miss2, 0.0)), 0.0).max(axis=-1)
    return (np.where(found, r_zone, np.nan), sw * (1e6 / radius_mm), np.maximum(miss, 0.0),
            depth)


def below_horizon(pose: SensorPose, resolution: int,
                  layout: ZoneLayout = UPRIGHT) -> NDArray[np.bool_]:
    """Zones whose whole cone points below horizontal (their upper edge does), shape (Z,).

    There the floor's returns join the target's pulse and bias the distance.
    """
    az, el, half = layout.angles_deg(resolution)
    top = local_axial_rays(az, el + half) @ pose.rotation().T
    return np.asarray(top[:, 2] < 1e-9)  # an upper edge exactly level counts as below


# --- the distance-convention factor of each zone ---------------------------------------
@lru_cache(maxsize=32)
def zone_cos_centre(resolution: int, fov_scale: float = 1.0) -> FloatArray:
    """Per upright zone, the radial-to-axial factor ``int cos^3 / int cos^2`` over the zone
    (the continuous limit of :class:`ZoneModel`'s ``cos_centre``; roll-free: it depends
    only on each ray's angle to the optical axis), shape (Z,), read-only and cached."""
    az_c, el_c = zone_angles_deg(resolution)
    az_c, el_c = az_c * fov_scale, el_c * fov_scale
    half_pitch = zone_pitch_deg(resolution) / 2.0 * fov_scale
    fine = (np.arange(64) + 0.5) / 64.0 * 2.0 - 1.0  # midpoints over one zone
    az_f = np.radians(az_c[:, None, None] + fine[None, :, None] * half_pitch)
    el_f = np.radians(el_c[:, None, None] + fine[None, None, :] * half_pitch)
    cos_g = 1.0 / np.sqrt(1.0 + np.tan(az_f) ** 2 + np.tan(el_f) ** 2)
    cos_centre = np.sum(cos_g**3, axis=(1, 2)) / np.sum(cos_g**2, axis=(1, 2))
    cos_centre.setflags(write=False)
    return cos_centre
