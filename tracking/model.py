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
silhouette (its weight has a square-root edge). For level sensors :func:`arc_returns`
integrates the same quantity continuously over each zone (see there), as a real chip
does: it is what the estimator ``best`` fits, and it does not depend on how any simulator
samples its cones. :class:`ZoneModel` / :func:`zone_returns` remain for pitched or rolled
sensors, a known floor, and calibration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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
and non-level rigs use it, the estimator uses :class:`ArcModel` for level sensors."""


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


# --- continuous model of level sensors ---------------------------------------------------
ARC_NODES = 5
"""Gauss-Legendre nodes per zone of :func:`arc_returns` (its integrand is smooth, see there)."""

@dataclass(frozen=True, eq=False)
class ArcModel:
    """Per-rig constants of the continuous forward model, zones of all sensors in one array.

    Zone ``i`` of sensor ``j`` is row ``j * resolution + i``. For a level sensor a zone is a
    bearing interval ``[phi_lo, phi_hi]`` (its azimuth range turned by the yaw) times an
    elevation range. ``vectors`` (N, 2, 6) holds horizontal vectors whose dot product with
    ``c - o`` (candidate axis minus optical centre) gives, in order: ``s_lo`` and
    ``-s_hi``, where ``s = D sin(phi_edge - phi_c) / R`` for the zone's two edges (``D`` and
    ``phi_c`` the candidate's range and bearing); the distances along the two edges (> 0:
    in front); and ``D cos(beta)``, ``D sin(beta)`` with ``beta`` the candidate's bearing
    from the optical axis. ``offsets`` (N, 6) is each vector's dot product with ``o``.
    ``elevation`` (N, 4): the elevation means of ``n^3`` and ``n^2`` (``n`` the horizontal
    length of a unit ray: a sub-ray's range is ``t_h / n``), each ``a0 + a1 cos^2(az)``;
    ``cos_centre`` (N,) the radial-to-axial factor (continuous limit of the sampled model's
    ``sum(cos^3) / sum(cos^2)``); ``stretch`` and ``slope`` (N,): the zone's mean ``1/n``
    weighting as ``stretch * (1 + slope cos^2(az))`` (a line fit, within 1e-4 over the
    field of view), which :func:`arc_returns` applies per node.
    """

    vectors: FloatArray
    offsets: FloatArray
    elevation: FloatArray
    cos_centre: FloatArray
    stretch: FloatArray
    slope: FloatArray

    @classmethod
    def build(cls, poses: tuple[SensorPose, ...] | list[SensorPose], resolution: int,
              radius_mm: float, layouts: Sequence[ZoneLayout] | None = None) -> ArcModel:
        """The constants of every zone of ``poses`` (level sensors only: ValueError else);
        ``layouts`` (one per pose, default upright) say which way each grid runs."""
        grid_size(resolution)
        tilted = [p.id for p in poses if p.pitch_deg != 0.0 or p.roll_deg != 0.0]
        if tilted:
            raise ValueError(f"the continuous model needs level sensors; {tilted} are "
                             "pitched or rolled (use ZoneModel)")
        layouts = list(layouts) if layouts is not None else [UPRIGHT] * len(poses)
        if len(layouts) != len(poses):
            raise ValueError(f"{len(layouts)} layouts for {len(poses)} sensors")
        vec_parts, off_parts, elev_parts, cos_parts, stretch_parts, slope_parts = \
            [], [], [], [], [], []
        for pose, layout in zip(poses, layouts, strict=True):
            az_u, _el_u = zone_angles_deg(resolution)
            perm = layout.permutation(resolution)
            az_c = az_u[perm] * layout.fov_scale
            half_pitch = zone_pitch_deg(resolution) / 2.0 * layout.fov_scale
            elev, cos_centre, stretch, slope = arc_zone_constants(resolution,
                                                                   layout.fov_scale)
            elev_parts.append(elev[perm])
            cos_parts.append(cos_centre[perm])
            stretch_parts.append(stretch[perm])
            slope_parts.append(slope[perm])
            yaw = math.radians(pose.yaw_deg)
            lo = yaw + np.radians(az_c - half_pitch)
            hi = yaw + np.radians(az_c + half_pitch)
            zeros = np.zeros(resolution)
            # sin(phi - phi_c) * D = e(phi) x (c - o) = e_y dx - e_x dy.
            v = np.stack([
                np.stack([np.sin(lo), -np.cos(lo)], -1) / radius_mm,
                np.stack([-np.sin(hi), np.cos(hi)], -1) / radius_mm,
                np.stack([np.cos(lo), np.sin(lo)], -1),
                np.stack([np.cos(hi), np.sin(hi)], -1),
                np.stack([zeros + math.cos(yaw), zeros + math.sin(yaw)], -1),
                np.stack([zeros - math.sin(yaw), zeros + math.cos(yaw)], -1),
            ], axis=-1)  # (Z, 2, 6)
            vec_parts.append(v)
            off_parts.append(np.einsum("j,zjc->zc", pose.position_mm[:2], v))
        if not poses:
            empty = np.zeros((0,))
            return cls(np.zeros((0, 2, 6)), np.zeros((0, 6)), np.zeros((0, 4)), empty,
                       empty, empty)
        return cls(np.concatenate(vec_parts), np.concatenate(off_parts),
                   np.concatenate(elev_parts), np.concatenate(cos_parts),
                   np.concatenate(stretch_parts), np.concatenate(slope_parts))


@lru_cache(maxsize=32)
def arc_zone_constants(resolution: int, fov_scale: float = 1.0
                        ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Pose-independent constants of :class:`ArcModel` per upright zone (cached: they
    cost a few milliseconds and the rig learner rebuilds models as it learns):
    ``elevation`` (Z, 4), ``cos_centre``, ``stretch`` and ``slope`` (Z,)."""
    az_c, el_c = zone_angles_deg(resolution)
    az_c, el_c = az_c * fov_scale, el_c * fov_scale
    half_pitch = zone_pitch_deg(resolution) / 2.0 * fov_scale
    # Fine midpoint grids over one zone (relative offsets), for the elevation integrals
    # and the axial factor.
    fine = (np.arange(64) + 0.5) / 64.0 * 2.0 - 1.0
    el_fine = np.radians(el_c[:, None] + fine[None, :] * half_pitch)  # (Z, F)
    t2 = np.tan(el_fine) ** 2
    c2_fit = np.linspace(0.70, 1.0, 7)
    # n^2 = 1 / (1 + tan^2(el) cos^2(az)) for the ray (1, tan az, tan el).
    n2 = 1.0 / (1.0 + t2[:, :, None] * c2_fit[None, None, :])  # (Z, F, C)
    a3 = (n2**1.5).mean(axis=1)
    a2 = n2.mean(axis=1)
    elev = np.zeros((resolution, 4))
    for k in range(resolution):
        elev[k, 1], elev[k, 0] = np.polyfit(c2_fit, a3[k], 1)
        elev[k, 3], elev[k, 2] = np.polyfit(c2_fit, a2[k], 1)
    az_f = np.radians(az_c[:, None, None] + fine[None, :, None] * half_pitch)
    el_f = np.radians(el_c[:, None, None] + fine[None, None, :] * half_pitch)
    cos_g = 1.0 / np.sqrt(1.0 + np.tan(az_f) ** 2 + np.tan(el_f) ** 2)
    cos_centre = np.sum(cos_g**3, axis=(1, 2)) / np.sum(cos_g**2, axis=(1, 2))
    # A sub-ray's range is t_h / n: the zone's mean range carries the factor
    # A2 / A3 (mean n^2 over mean n^3), taken at the zone's centre azimuth.
    # 1/n = sqrt(1 + tan^2(el) cos^2(az)): fit A2/A3 = s0 (1 + s1 cos^2(az)) per zone.
    ratio = a2 / a3  # (Z, C) at c2_fit
    stretch = np.zeros(resolution)
    slope = np.zeros(resolution)
    for k in range(resolution):
        b1, b0 = np.polyfit(c2_fit, ratio[k], 1)
        stretch[k], slope[k] = b0, b1 / b0
    for arr in (elev, cos_centre, stretch, slope):
        arr.setflags(write=False)
    return elev, cos_centre, stretch, slope


_GL_X, _GL_W = np.polynomial.legendre.leggauss(ARC_NODES)
_GL_NODES = np.stack([(1.0 - _GL_X) / 2.0, -(1.0 + _GL_X) / 2.0])
"""(2, Q): the Gauss nodes from (theta_lo, -theta_hi)."""
_GL_NODES_SUM = np.vstack([_GL_NODES.T, np.ones((1, 2))])
"""(Q + 1, 2): the nodes plus a row giving ``theta_lo - theta_hi`` (negative: the clipped
edges enclose some of the silhouette), so one product gives both."""
ARC_COLUMNS = (0, 1, 2, 4, 5)
"""The :class:`ArcModel` vector columns :func:`arc_integrate` reads: ``s_lo``, ``-s_hi``, the
distance along the lower edge, ``D cos(beta)`` and ``D sin(beta)``."""


def arc_returns(vectors: FloatArray, offsets: FloatArray, scale: FloatArray,
                slope: FloatArray, centres_xy_mm: FloatArray, radius_mm: float,
                elevation: FloatArray | None = None
                ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Predicted distance of some zones of an :class:`ArcModel` for candidate axes.

    ``vectors`` (2, M*6) and ``offsets`` (M*6,) are the chosen zones' rows of
    :class:`ArcModel` (``vectors`` transposed to (2, N, 6) and flattened), ``scale`` (M,)
    their ``stretch`` times (axial model) ``cos_centre``, ``slope`` their slope, (M,) or
    repeated for each candidate as (K*M, 1); ``centres_xy_mm`` is (K, 2). Returns
    ``distance_mm`` (K, M), nan where the zone's cone misses the cylinder, and ``gap`` (K,
    M): the horizontal distance from the axis to the zone's nearest bearing, in radii (above
    1 the zone misses the cylinder by ``R (gap - 1)``; below 1 the cylinder reaches
    ``R (1 - gap)`` into it; negative when the zone's bearings include the axis'; not
    meaningful for a candidate behind the sensor) and ``range_mm`` (K, M), the horizontal
    range from the optical centre to the axis.

    The integral is the continuous limit of :func:`zone_returns` for a level sensor:
    ``r = int w t / int w`` over the zone's bearings ``psi`` (from the candidate's
    centre, at range ``D``), ``w = half / t_h^2``, ``w t = half / t_h`` (the elevation
    factors ``n^3``, ``n^2`` vary by less than 0.1 % across one zone's bearings and cancel).
    Substituting ``sin(theta) = D sin(psi) / R`` maps the silhouette to ``theta`` in
    [-pi/2, pi/2] with ``half = R cos(theta)`` and ``dpsi = half / (D cos psi) dtheta``;
    with ``q = R / D`` and ``u = cos(psi) - q cos(theta)`` (= ``t_h / D``)::

        r = D * sum(w_j g_j) / sum(w_j g_j / u_j),   g = cos^2(theta) / (cos(psi) u)

    a smooth integrand (the square-root edge of the silhouette is gone), so a few
    Gauss-Legendre nodes between the zone's clipped edges integrate it to a few hundredths
    of a millimetre and the prediction is smooth in (x, y).
    """
    k = centres_xy_mm.shape[0]
    m = scale.shape[0]
    proj = (centres_xy_mm @ vectors - offsets).reshape(k, m, 6)
    columns = proj.transpose(0, 2, 1)[:, list(ARC_COLUMNS)]  # (K, 5, M)
    slope_m = np.asarray(slope, dtype=np.float64).reshape(-1)[:m]
    r, found, gap, d = arc_integrate(columns, m, scale, slope_m, radius_mm, elevation)
    return np.where(found, r, np.nan), gap, d


def arc_integrate(columns: FloatArray, n: int, scale: FloatArray, slope: FloatArray,
                  radius_mm: float, elevation: FloatArray | None = None
                  ) -> tuple[FloatArray, NDArray[np.bool_], FloatArray, FloatArray]:
    """The body of :func:`arc_returns`: from the candidates' projections ``columns``
    (K, 5, M; the :data:`ARC_COLUMNS` of each zone's vectors dotted with ``c - o``), the
    ``distance_mm`` (K, n) of the first ``n`` zones (finite but meaningless where ``found``
    (K, n) is False), and ``gap`` and ``range_mm`` (K, M) of all of them; ``scale`` and
    ``slope`` are the first ``n`` zones'.

    The estimator needs the integral only for the zones that saw the target (the others
    only enter through ``gap`` and the range), and counts numpy calls (about a microsecond
    each), so each quantity is one call over candidates, zones and Gauss nodes at once.
    """
    s_all = columns[:, :2]  # D sin(psi) / R at the lower edge and minus that at the upper edge
    gap = np.maximum(s_all[:, 0], s_all[:, 1])  # (K, M)
    d_all = np.hypot(columns[:, 3], columns[:, 4])
    s = s_all[:, :, :n]
    th = np.arcsin(np.minimum(np.maximum(s, -1.0), 1.0))  # (K, 2, n): theta_lo, -theta_hi
    nodes = _GL_NODES_SUM @ th  # (K, Q + 1, n): theta at the Gauss nodes, theta_lo - theta_hi
    # Found: the clipped edges enclose some of the silhouette, and the zone looks toward
    # the axis (its edges are at most 15 degrees apart, so one edge decides).
    found = (nodes[:, ARC_NODES] < 0.0) & (columns[:, 2, :n] > 0.0)
    sin_t = np.sin(nodes[:, :ARC_NODES])
    cos2_t = 1.0 - sin_t * sin_t
    d = d_all[:, :n]
    inv_d = 1.0 / np.maximum(d, 1.001 * radius_mm)
    q = (radius_mm * inv_d)[:, None]
    sin_p = sin_t * q
    cos_p = np.sqrt(1.0 - sin_p * sin_p)
    u = cos_p - np.sqrt(cos2_t) * q
    g = cos2_t / (cos_p * u)
    # cos(az) of the node's bearing from the optical axis: beta + psi.
    beta = columns[:, 3:5, :n] * inv_d[:, None]  # (K, 2, n): cos(beta), sin(beta)
    cos_az = cos_p * beta[:, :1] - sin_p * beta[:, 1:]
    if elevation is not None:  # exact elevation factors (reference)
        c2 = cos_az * cos_az
        el = elevation[:n].T[:, None, :]  # (4, 1, n)
        num = _GL_W @ (g * (el[2] + el[3] * c2))
        den = _GL_W @ (g * (el[0] + el[1] * c2) / u)
    else:
        num = _GL_W @ (g + g * cos_az * cos_az * slope)
        den = _GL_W @ (g / u)
    r = d * num / np.where(found, den, 1.0) * scale
    return r, found, gap, d_all
