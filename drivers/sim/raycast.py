"""Vectorised ray casting against the simulator's few primitive shapes.

Every function takes rays as one origin ``(3,)`` and unit directions ``(R, 3)`` and returns,
per ray, the distance along the ray to the first hit (``inf`` for none), the surface's
reflectance, the cosine of the incidence angle (between the ray and the surface normal) and
the range the return carries beyond the surface (``excess_mm``: light scattered below a
target's surface; zero for boards, floor and walls). Which surface is first is decided by
the geometric distance alone.
Shapes: infinite planes (floor, room walls), axis-aligned boxes (the frame's boards) and
vertical cylinders of finite height (targets). No loops over rays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

_EPS = 1e-9


@dataclass(frozen=True)
class Plane:
    """Points p with ``normal . p = offset_mm`` (normal is a unit vector)."""

    normal: tuple[float, float, float]
    offset_mm: float
    reflectance: float
    name: str = "plane"


@dataclass(frozen=True)
class Box:
    """Axis-aligned box between two corners (mm)."""

    lo_mm: tuple[float, float, float]
    hi_mm: tuple[float, float, float]
    reflectance: float
    name: str = "box"


@dataclass(frozen=True)
class Cylinder:
    """Vertical cylinder, axis at (x, y), spanning ``z_lo_mm``..``z_hi_mm``."""

    x_mm: float
    y_mm: float
    radius_mm: float
    z_lo_mm: float
    z_hi_mm: float
    reflectance: float
    excess_mm: float = 0.0


@dataclass(frozen=True)
class Hits:
    """First hit per ray: range (mm, inf if none), reflectance, cos(incidence), excess."""

    range_mm: FloatArray
    reflectance: FloatArray
    cos_incidence: FloatArray
    excess_mm: FloatArray | None = None  # None: no excess on any ray

    @classmethod
    def empty(cls, n: int) -> Hits:
        return cls(np.full(n, np.inf), np.zeros(n), np.zeros(n))

    @property
    def optical_range_mm(self) -> FloatArray:
        """The range the returning light says: geometric range plus excess."""
        return self.range_mm if self.excess_mm is None else self.range_mm + self.excess_mm

    def subset(self, mask: NDArray[np.bool_]) -> Hits:
        """The hits of the rays where ``mask`` is True."""
        return Hits(self.range_mm[mask], self.reflectance[mask], self.cos_incidence[mask],
                    None if self.excess_mm is None else self.excess_mm[mask])

    def nearest(self, other: Hits) -> Hits:
        """Per ray, whichever of the two hits is geometrically closer."""
        take = other.range_mm < self.range_mm
        if self.excess_mm is None and other.excess_mm is None:
            excess = None
        else:
            mine = np.zeros_like(self.range_mm) if self.excess_mm is None else self.excess_mm
            theirs = np.zeros_like(other.range_mm) if other.excess_mm is None \
                else other.excess_mm
            excess = np.where(take, theirs, mine)
        return Hits(np.where(take, other.range_mm, self.range_mm),
                    np.where(take, other.reflectance, self.reflectance),
                    np.where(take, other.cos_incidence, self.cos_incidence), excess)


def cast_planes(origin: FloatArray, dirs: FloatArray, planes: list[Plane]) -> Hits:
    """First plane hit per ray."""
    hits = Hits.empty(dirs.shape[0])
    if not planes:
        return hits
    normals = np.array([p.normal for p in planes], dtype=np.float64)  # (P, 3)
    offsets = np.array([p.offset_mm for p in planes])
    refl = np.array([p.reflectance for p in planes])
    denom = dirs @ normals.T  # (R, P)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (offsets - normals @ origin)[None, :] / denom
    t = np.where((np.abs(denom) > _EPS) & (t > _EPS), t, np.inf)
    idx = np.argmin(t, axis=1)
    rows = np.arange(dirs.shape[0])
    best = t[rows, idx]
    return Hits(best, np.where(np.isfinite(best), refl[idx], 0.0),
                np.where(np.isfinite(best), np.abs(denom[rows, idx]), 0.0))


def cast_boxes(origin: FloatArray, dirs: FloatArray, boxes: list[Box]) -> Hits:
    """First box hit per ray (slab method); rays starting inside a box are ignored."""
    hits = Hits.empty(dirs.shape[0])
    if not boxes:
        return hits
    lo = np.array([b.lo_mm for b in boxes], dtype=np.float64)  # (B, 3)
    hi = np.array([b.hi_mm for b in boxes], dtype=np.float64)
    refl = np.array([b.reflectance for b in boxes])
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs  # (R, 3); inf where a component is 0
        t1 = (lo[None, :, :] - origin) * inv[:, None, :]  # (R, B, 3)
        t2 = (hi[None, :, :] - origin) * inv[:, None, :]
    t_near_axis = np.fmin(t1, t2)
    t_far_axis = np.fmax(t1, t2)
    # A zero direction component gives nan for an origin on the slab face: treat as open.
    t_near_axis = np.where(np.isnan(t_near_axis), -np.inf, t_near_axis)
    t_far_axis = np.where(np.isnan(t_far_axis), np.inf, t_far_axis)
    entry_axis = np.argmax(t_near_axis, axis=2)  # (R, B): the face entered -> its normal axis
    t_near = np.max(t_near_axis, axis=2)
    t_far = np.min(t_far_axis, axis=2)
    t = np.where((t_near <= t_far) & (t_near > _EPS), t_near, np.inf)
    idx = np.argmin(t, axis=1)
    rows = np.arange(dirs.shape[0])
    best = t[rows, idx]
    axis = entry_axis[rows, idx]
    cos_inc = np.abs(dirs[rows, axis])
    found = np.isfinite(best)
    return Hits(best, np.where(found, refl[idx], 0.0), np.where(found, cos_inc, 0.0))


@dataclass(frozen=True)
class RayBundle:
    """Rays from one origin with their horizontal parts precomputed (for cylinder casts)."""

    origin: FloatArray  # (3,)
    dirs: FloatArray  # (R, 3) unit vectors
    u_xy: FloatArray  # (R, 2) unit horizontal direction (zero for vertical rays)
    h_norm: FloatArray  # (R,) length of the horizontal part of each unit ray

    @classmethod
    def of(cls, origin: FloatArray, dirs: FloatArray) -> RayBundle:
        h = np.hypot(dirs[:, 0], dirs[:, 1])
        safe = np.where(h > _EPS, h, 1.0)
        u = np.where((h > _EPS)[:, None], dirs[:, :2] / safe[:, None], 0.0)
        return cls(origin, dirs, u, h)


def cast_cylinders(rays: RayBundle, cylinders: list[Cylinder]) -> Hits:
    """First hit on the curved side of any vertical cylinder (caps are ignored: targets are
    taller than anything the sensors see above them).

    In the horizontal plane, with ``o`` the axis relative to the origin and ``u`` the ray's
    unit horizontal direction: ``along = u . o``, ``off = u x o``; the ray meets the circle
    when ``|off| < R`` at horizontal distance ``along - sqrt(R^2 - off^2)``, i.e. at
    ``t = that / |d_xy|`` along the unit 3D ray, where the surface normal makes
    ``cos(inc) = |d_xy| * sqrt(R^2 - off^2) / R`` with the ray.
    """
    n = rays.dirs.shape[0]
    if not cylinders:
        return Hits.empty(n)
    c = np.array([[cy.x_mm, cy.y_mm] for cy in cylinders], dtype=np.float64)  # (C, 2)
    rad = np.array([cy.radius_mm for cy in cylinders])
    z_lo = np.array([cy.z_lo_mm for cy in cylinders])
    z_hi = np.array([cy.z_hi_mm for cy in cylinders])
    refl = np.array([cy.reflectance for cy in cylinders])
    excess = np.array([cy.excess_mm for cy in cylinders])
    o = c - rays.origin[:2]  # (C, 2)
    outside = np.sum(o * o, axis=1) > rad**2  # a ray starting inside sees nothing of it
    u = rays.u_xy
    along = u @ o.T  # (R, C)
    off = u[:, 0:1] * o[None, :, 1] - u[:, 1:2] * o[None, :, 0]
    half2 = rad**2 - off * off
    cand = (half2 > 0) & (along > 0) & outside[None, :]
    t = np.full(along.shape, np.inf)
    cos_inc = np.zeros(along.shape)
    if cand.any():
        ri, ci = np.nonzero(cand)
        half = np.sqrt(half2[ri, ci])
        h = rays.h_norm[ri]
        tt = (along[ri, ci] - half) / h
        z = rays.origin[2] + tt * rays.dirs[ri, 2]
        ok = (tt > _EPS) & (z >= z_lo[ci]) & (z <= z_hi[ci])
        t[ri[ok], ci[ok]] = tt[ok]
        cos_inc[ri[ok], ci[ok]] = h[ok] * half[ok] / rad[ci[ok]]
    idx = np.argmin(t, axis=1)
    rows = np.arange(n)
    best = t[rows, idx]
    found = np.isfinite(best)
    return Hits(best, np.where(found, refl[idx], 0.0), np.where(found, cos_inc[rows, idx], 0.0),
                np.where(found, excess[idx], 0.0) if excess.any() else None)
