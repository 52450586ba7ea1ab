"""Continuous forward model for sensors in any pose: each zone's cone as bearing pieces.

``best`` fits what a zone reports when a vertical cylinder of radius ``R`` stands at a
candidate axis. For an infinitely tall vertical cylinder only two things about a sub-ray
of the zone matter (:class:`tracking.model.ZoneModel`): its horizontal direction, a world
bearing ``phi``, and its horizontal length ``n = |u_xy|`` (its range is ``t_h / n``, its
weight ``cos(i) / t^2 = n^3 half / (R t_h^2)``). So a zone is fully described by two
densities over bearing: ``a(phi)``, the sum of ``n^3`` of its sub-rays per radian of
bearing, and ``b(phi)``, the sum of ``n^2``. A level sensor's zone has nearly uniform
densities over its azimuth interval; a zone of a sensor rolled by 45 deg is a diamond whose
shadow on the bearing axis is a triangle; at other rolls or with a pitch, a trapezoid.

Each zone is therefore split into *pieces* at the bearings of its corners (where the
shadow's slope changes), at most three, pieces narrower than :data:`MIN_PIECE` of the zone
merged into their neighbour, and on each piece the two densities are quadratics in bearing,
the least-squares projection (Legendre P0..P2) of a 48 x 48 sampling of the zone: mass,
centroid and spread match. The reported range is::

    r = sum_pieces int b(phi) half / t_h dphi / sum_pieces int a(phi) half / t_h^2 dphi

integrated on each piece continuously with the substitution of
the level arc model it replaced (``sin(theta) = D sin(psi) / R``: a smooth integrand, a
few Gauss-Legendre nodes per piece), times the zone's radial-to-axial factor under the
``axial`` convention. Level and rolled sensors cost the same (one to three pieces a zone,
one vectorised pass), the prediction is smooth in the candidate position, and the
constants depend only on roll, pitch, layout and field of view (a yaw turns the bearings).
The floor is not modelled (zones below the horizon are suspect in ``best``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from tracking.geometry import (
    SensorPose,
    grid_size,
    local_axial_rays,
    rotation_matrix,
)
from tracking.layout import UPRIGHT, ZoneLayout

FloatArray = NDArray[np.float64]

NODES = 6
"""Gauss-Legendre nodes per piece (a piece is at most a zone wide; the integrand is smooth).
Against a 64 x 64 sampled cone (tests/tracking/test_tracking_cone.py) 6 nodes give 0.05-
0.17 mm at the 90th percentile in level, rolled and pitched poses; 4 nodes gave 0.39 mm for
a level 4x4 zone; more than 6 change nothing (the rest is the density's shape near a
rolled zone's corners). Per frame pair 6 cost about 3 % more than 4."""
MIN_PIECE = 0.06
"""Pieces narrower than this share of their zone's bearing span are merged into a
neighbour (a level sensor's zone is one piece, a zone rolled by 45 deg two; at 4x4 each
piece is halved: a 15 deg zone needs more than four nodes)."""
FINE = 48
"""Samples per zone axis for the pieces' masses and centroids."""

_GL_X, _GL_W = np.polynomial.legendre.leggauss(NODES)
_NODES_SUM = np.vstack([np.ones((1, 2)),
                        np.stack([(1.0 - _GL_X) / 2.0, -(1.0 + _GL_X) / 2.0]).T])
"""(Q + 1, 2): from (theta_lo, -theta_hi) theta_lo - theta_hi, then the thetas at the
nodes (last: each candidate's nodes are one contiguous block for the sine)."""
_W = _GL_W / 2.0
"""Gauss weights on [0, 1] of a piece's theta range (times its length below)."""

_LEGENDRE_NORM = np.array([1.0, 3.0, 5.0])
"""``2 l + 1`` of Legendre P0..P2: a projection's coefficient is that times the mean."""

PIECE_COLUMNS = 5
"""Per piece, the projections of ``[x, y, 1]``: ``D sin(lo - phi_c) / R``,
``-D sin(hi - phi_c) / R``, the distance along the lower edge (> 0: in front), and the
candidate's offsets ``dx``, ``dy`` from the optical centre."""
ZONE_COLUMNS = 4
"""Per zone (its outer edges): ``s_lo``, ``-s_hi``, ``dx``, ``dy``."""


@dataclass(frozen=True, eq=False)
class ZonePieces:
    """Yaw-free piece constants of one sensor's zones (chip order), from
    :func:`zone_pieces`: bearings relative to the sensor's yaw (radians)."""

    zone: NDArray[np.intp]
    """(P,) chip zone of each piece (pieces of a zone are consecutive, by bearing)."""
    lo: FloatArray
    hi: FloatArray
    """(P,) the piece's bearing interval."""
    density: FloatArray
    """(P, 6): ``a`` and ``b`` per radian of bearing as quadratics in the piece's fraction
    ``f`` (0 at lo, 1 at hi): ``a0, a1, a2, b0, b1, b2`` with ``a = a0 + a1 f + a2 f^2``."""
    zone_lo: FloatArray
    zone_hi: FloatArray
    """(Z,) each zone's whole bearing span."""
    cos_centre: FloatArray
    """(Z,) radial-to-axial factor (``int cos^3 / int cos^2`` over the zone)."""


def _zone_grid(resolution: int, layout: ZoneLayout, fine: int
               ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float]:
    """Chip-order zone centres (deg), offsets of a fine grid over a zone and of its
    boundary (in units of the half width), and the half width (deg)."""
    az, el, half = layout.angles_deg(resolution)
    grid = (np.arange(fine) + 0.5) / fine * 2.0 - 1.0
    edge = np.linspace(-1.0, 1.0, 17)
    ring = np.concatenate([np.column_stack([edge, np.full(17, s)]) for s in (-1.0, 1.0)]
                          + [np.column_stack([np.full(17, s), edge]) for s in (-1.0, 1.0)])
    return az, el, grid, ring, half


def _bearing_and_n(az_deg: FloatArray, el_deg: FloatArray, rot: FloatArray
                   ) -> tuple[FloatArray, FloatArray]:
    return _turned(_unit_rays(az_deg, el_deg), rot)


def _unit_rays(az_deg: FloatArray, el_deg: FloatArray) -> FloatArray:
    local = local_axial_rays(az_deg, el_deg)
    local /= np.linalg.norm(local, axis=-1, keepdims=True)
    return local


def _turned(local: FloatArray, rot: FloatArray) -> tuple[FloatArray, FloatArray]:
    """World bearing and horizontal length of unit sensor-frame rays under ``rot``."""
    d = local @ rot.T
    return np.arctan2(d[..., 1], d[..., 0]), np.hypot(d[..., 0], d[..., 1])


@lru_cache(maxsize=8)
def _fine_samples(resolution: int, fov_scale: float) -> tuple[FloatArray, FloatArray]:
    """The unit rays of every upright zone's fine samples (Z, FINE^2, 3), uniform in angle
    as the chip's zones (and the simulator), and each zone's radial-to-axial factor (the
    continuous limit of sum(cos^3) / sum(cos^2)): both free of roll and pitch, so a new
    roll only turns them."""
    az, el, grid, _ring, half = _zone_grid(resolution, ZoneLayout(fov_scale=fov_scale), FINE)
    ga, ge = np.meshgrid(grid, grid, indexing="xy")
    s_az = az[:, None] + ga.ravel()[None] * half
    s_el = el[:, None] + ge.ravel()[None] * half
    local = _unit_rays(s_az, s_el)
    cos_g = 1.0 / np.sqrt(1.0 + np.tan(np.radians(s_az)) ** 2 + np.tan(np.radians(s_el)) ** 2)
    cos_centre = np.sum(cos_g**3, axis=1) / np.sum(cos_g**2, axis=1)
    local.setflags(write=False)
    return local, cos_centre


@lru_cache(maxsize=64)
def zone_pieces(resolution: int, roll_deg: float = 0.0, pitch_deg: float = 0.0,
                layout: ZoneLayout = UPRIGHT) -> ZonePieces:
    """The pieces of every zone of a sensor with this roll, pitch and layout (cached: the
    rig learner rebuilds estimators as it learns).

    A layout's reversed rows or columns only permute the zones (chip zone ``k`` has upright
    zone ``perm[k]``'s direction, and each zone's pieces depend on its direction alone), so
    only the upright grid of each roll, pitch and field of view is integrated (12-16 ms at
    8x8 once the roll-free fine samples are built, 25-35 ms before these changes: a burst
    the sensors' reading threads wait for); a turned-over or mirrored grid is that one's
    pieces reordered (well under a millisecond)."""
    grid_size(resolution)
    if layout.rows_reversed or layout.columns_reversed:
        return _permuted(zone_pieces(resolution, roll_deg, pitch_deg,
                                     ZoneLayout(fov_scale=layout.fov_scale)),
                         layout.permutation(resolution))
    rot = rotation_matrix(0.0, pitch_deg, roll_deg)
    az, el, _grid, ring, half = _zone_grid(resolution, layout, FINE)
    fine, cos_centre = _fine_samples(resolution, layout.fov_scale)
    phi, n = _turned(fine, rot)  # (Z, F*F)
    b_az = az[:, None] + ring[None, :, 0] * half
    b_el = el[:, None] + ring[None, :, 1] * half
    phi_edge, _n = _bearing_and_n(b_az, b_el, rot)
    corners = _bearing_and_n(az[:, None] + np.array([-1, 1, -1, 1.0])[None] * half,
                             el[:, None] + np.array([-1, -1, 1, 1.0])[None] * half, rot)[0]
    zone_lo, zone_hi = phi_edge.min(axis=1), phi_edge.max(axis=1)
    weight = 1.0 / (FINE * FINE)
    zone_of: list[int] = []
    los: list[float] = []
    his: list[float] = []
    dens: list[list[float]] = []
    for k in range(resolution):
        lo_k, hi_k = float(zone_lo[k]), float(zone_hi[k])
        span = hi_k - lo_k
        inner = sorted(float(c) for c in corners[k])[1:3]
        knots = [lo_k]
        for c in inner:
            if c - knots[-1] >= MIN_PIECE * span and hi_k - c >= MIN_PIECE * span:
                knots.append(c)
        knots.append(hi_k)
        if resolution == 16:  # 15 deg zones: halves, so that NODES nodes suffice
            knots = [*sorted({*knots, *((a + b) / 2.0 for a, b in itertools.pairwise(knots))})]
        p, nn = phi[k], n[k]
        for a, b in itertools.pairwise(knots):
            inside = (p >= a) & (p < b) if b < hi_k else (p >= a)
            w = b - a
            x = (p[inside] - a) * (2.0 / w) - 1.0
            legendre = np.empty((3, x.shape[0]))  # P0, P1, P2 (no np.stack: 190 pieces)
            legendre[0] = 1.0
            legendre[1] = x
            np.multiply(1.5 * x, x, out=legendre[2])
            legendre[2] -= 0.5
            row = []
            n_in = nn[inside]
            norm = _LEGENDRE_NORM / w
            for power in (3, 2):
                v = n_in**power * weight
                # Least-squares projection of the density on P0..P2 over the piece, per
                # radian: c_l = (2l + 1) / 2 * int rho P_l dx, dx = 2 dphi / w.
                c = (legendre @ v) * norm
                # As a polynomial in the piece's fraction f = (x + 1) / 2:
                # c0 + c1 (2f - 1) + c2 (6f^2 - 6f + 1).
                row += [c[0] - c[1] + c[2], 2.0 * c[1] - 6.0 * c[2], 6.0 * c[2]]
            zone_of.append(k)
            los.append(a)
            his.append(b)
            dens.append(row)
    out = ZonePieces(np.array(zone_of, dtype=np.intp), np.array(los), np.array(his),
                     np.array(dens), zone_lo, zone_hi, cos_centre)
    for arr in (out.zone, out.lo, out.hi, out.density, out.zone_lo, out.zone_hi,
                out.cos_centre):
        arr.setflags(write=False)
    return out


def _permuted(upright: ZonePieces, perm: NDArray[np.intp]) -> ZonePieces:
    """The pieces of a grid whose chip zone ``k`` looks where upright zone ``perm[k]``
    does: each zone's pieces moved, in order, to its new place."""
    first = np.searchsorted(upright.zone, np.arange(perm.shape[0] + 1))
    counts = (first[1:] - first[:-1])[perm]
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    pieces = np.repeat(first[:-1][perm] - offsets, counts) + np.arange(int(counts.sum()))
    out = ZonePieces(np.repeat(np.arange(perm.shape[0]), counts).astype(np.intp),
                     upright.lo[pieces], upright.hi[pieces], upright.density[pieces],
                     upright.zone_lo[perm], upright.zone_hi[perm], upright.cos_centre[perm])
    for arr in (out.zone, out.lo, out.hi, out.density, out.zone_lo, out.zone_hi,
                out.cos_centre):
        arr.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class ConeModel:
    """Per-rig constants of the continuous model, all sensors' zones fused (zone ``i`` of
    sensor ``j`` is row ``j * resolution + i``), in homogeneous, quantity-major form:
    ``[x, y, 1] @ piece_rows`` gives every piece's :data:`PIECE_COLUMNS` projections,
    ``[x, y, 1] @ zone_rows`` every zone's :data:`ZONE_COLUMNS`."""

    piece_rows: FloatArray
    """(3, 5, P)."""
    zone_rows: FloatArray
    """(3, 4, N)."""
    reach_rows: FloatArray
    """(3, 4, N): ``s_lo``, ``s_hi`` (the cylinder comes within ``R * reach`` of the zone's
    bearings when both are below ``reach``) and minus the distances along both edges
    (in front: below 0)."""
    density: FloatArray
    """(P, 6): the pieces' density polynomials (:attr:`ZonePieces.density`)."""
    width: FloatArray
    """(P,) piece widths (radians)."""
    zone_of_piece: NDArray[np.intp]
    """(P,) fused zone row of each piece."""
    first_piece: NDArray[np.intp]
    """(N + 1,) where each zone's pieces start (and the end)."""
    cos_centre: FloatArray
    """(N,)."""

    @classmethod
    def build(cls, poses: Sequence[SensorPose], resolution: int, radius_mm: float,
              layouts: Sequence[ZoneLayout] | None = None) -> ConeModel:
        """The constants of every zone of ``poses`` (any yaw, pitch and roll)."""
        grid_size(resolution)
        layouts = list(layouts) if layouts is not None else [UPRIGHT] * len(poses)
        if len(layouts) != len(poses):
            raise ValueError(f"{len(layouts)} layouts for {len(poses)} sensors")
        piece_parts, zone_parts, reach_parts, dens, widths, owners, cos_parts = \
            [], [], [], [], [], [], []
        for j, (pose, layout) in enumerate(zip(poses, layouts, strict=True)):
            zp = zone_pieces(resolution, float(pose.roll_deg), float(pose.pitch_deg), layout)
            yaw = math.radians(pose.yaw_deg)
            o = pose.position_mm[:2]
            lo, hi = zp.lo + yaw, zp.hi + yaw
            zlo, zhi = zp.zone_lo + yaw, zp.zone_hi + yaw
            ones, zeros = np.ones_like(lo), np.zeros_like(lo)
            # sin(edge - phi_c) * D = e(edge) x (c - o) = e_y dx - e_x dy.
            pv = np.stack([
                np.stack([np.sin(lo), -np.cos(lo)], -1) / radius_mm,
                np.stack([-np.sin(hi), np.cos(hi)], -1) / radius_mm,
                np.stack([np.cos(lo), np.sin(lo)], -1),
                np.stack([ones, zeros], -1), np.stack([zeros, ones], -1)], axis=-1)  # (P,2,5)
            piece_parts.append(np.concatenate([pv.transpose(1, 2, 0),
                                               -np.einsum("j,pjc->cp", o, pv)[None]]))
            zo, zz = np.ones_like(zlo), np.zeros_like(zlo)
            zv = np.stack([
                np.stack([np.sin(zlo), -np.cos(zlo)], -1) / radius_mm,
                np.stack([-np.sin(zhi), np.cos(zhi)], -1) / radius_mm,
                np.stack([zo, zz], -1), np.stack([zz, zo], -1)], axis=-1)  # (Z, 2, 4)
            zone_parts.append(np.concatenate([zv.transpose(1, 2, 0),
                                              -np.einsum("j,zjc->cz", o, zv)[None]]))
            rv = np.stack([
                np.stack([np.sin(zlo), -np.cos(zlo)], -1) / radius_mm,
                np.stack([np.sin(zhi), -np.cos(zhi)], -1) / -radius_mm,
                -np.stack([np.cos(zlo), np.sin(zlo)], -1),
                -np.stack([np.cos(zhi), np.sin(zhi)], -1)], axis=-1)
            reach_parts.append(np.concatenate([rv.transpose(1, 2, 0),
                                               -np.einsum("j,zjc->cz", o, rv)[None]]))
            dens.append(zp.density)
            widths.append(zp.hi - zp.lo)
            owners.append(zp.zone + j * resolution)
            cos_parts.append(zp.cos_centre)
        if not poses:
            return cls(np.zeros((3, 5, 0)), np.zeros((3, 4, 0)), np.zeros((3, 4, 0)),
                       np.zeros((0, 6)), np.zeros(0), np.zeros(0, dtype=np.intp),
                       np.zeros(1, dtype=np.intp), np.zeros(0))
        owner = np.concatenate(owners)
        first = np.searchsorted(owner, np.arange(len(poses) * resolution + 1))
        return cls(np.concatenate(piece_parts, axis=2), np.concatenate(zone_parts, axis=2),
                   np.concatenate(reach_parts, axis=2), np.concatenate(dens),
                   np.concatenate(widths), owner, first.astype(np.intp),
                   np.concatenate(cos_parts))

    def pieces_of(self, zones: NDArray[np.intp]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """The pieces of some zones (fused rows) and where each zone's begin among them."""
        starts, ends = self.first_piece[zones], self.first_piece[zones + 1]
        counts = ends - starts
        if zones.size == 0:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
        pieces = np.repeat(starts - offsets, counts) + np.arange(int(counts.sum()))
        return pieces.astype(np.intp), offsets


@dataclass(frozen=True, eq=False)
class ConeZones:
    """The model restricted to a zone set: the first ``n`` zones' pieces integrated, all
    ``M`` zones' outer edges for the gap and range (:meth:`ConeModel.subset`)."""

    rows: FloatArray
    """(3, 5 * P + 4 * M): the pieces' columns, then the zones'."""
    pieces: int
    density: FloatArray
    """(6, P): the pieces' density polynomials, quantity-major."""
    inv_width: FloatArray
    starts: NDArray[np.intp] | None
    """Where each of the first ``n`` zones' pieces begin (None: one piece each)."""
    scale: FloatArray
    """(n,) the radial-to-axial factor under the axial convention, else 1."""
    poly: FloatArray
    """(3, 2, TILE, NODES, P): ``density`` as the coefficients ``c0, c1, c2`` of ``a`` and
    ``b`` stacked and repeated over :data:`TILE` candidates and the nodes; ``inv_width``
    likewise in ``tiled_inv_width`` (TILE, NODES, P). A numpy operation between arrays of
    one shape costs less than half of one that broadcasts a (P,) row over candidates and
    nodes, and both polynomials take one call per operation."""
    tiled_inv_width: FloatArray


TILE = 3
"""Candidates per model call the tiled constants of :class:`ConeZones` are shaped for
(``best``'s point and two forward differences; other counts broadcast, same results)."""


def _tiled(density: FloatArray, inv_width: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:attr:`ConeZones.poly` and ``tiled_inv_width`` of a quantity-major (6, P) density."""
    p = inv_width.shape[0]
    poly = np.ascontiguousarray(np.broadcast_to(
        density.reshape(2, 3, p).transpose(1, 0, 2)[:, :, None, None], (3, 2, TILE, NODES, p)))
    width = np.ascontiguousarray(np.broadcast_to(inv_width, (TILE, NODES, p)))
    poly.setflags(write=False)
    width.setflags(write=False)
    return poly, width


def subset(model: ConeModel, zones: NDArray[np.intp], n: int, axial: bool,
           used: ConeZones | None = None) -> ConeZones:
    """Constants of the zone set ``zones`` (fused rows; the first ``n`` saw the target).

    ``used``, the subset of ``zones[:n]`` alone, supplies the pieces' part (the costly
    one): the zone sets of consecutive fits mostly differ only in the empty zones."""
    if used is not None:
        p = used.pieces
        rows = np.concatenate([used.rows[:, :5 * p],
                               model.zone_rows[:, :, zones].reshape(3, -1)], axis=1)
        return ConeZones(rows, p, used.density, used.inv_width, used.starts, used.scale,
                         used.poly, used.tiled_inv_width)
    pieces, starts = model.pieces_of(zones[:n])
    p = pieces.size
    rows = np.concatenate([model.piece_rows[:, :, pieces].reshape(3, -1),
                           model.zone_rows[:, :, zones].reshape(3, -1)], axis=1)
    density = np.ascontiguousarray(model.density[pieces].T)
    scale = model.cos_centre[zones[:n]] if axial else np.ones(n)
    inv_width = 1.0 / model.width[pieces]
    return ConeZones(np.ascontiguousarray(rows), p, density, inv_width,
                     None if p == n else starts, scale, *_tiled(density, inv_width))


def cone_integrate(zs: ConeZones, proj: FloatArray, n: int, radius_mm: float
                   ) -> tuple[FloatArray, NDArray[np.bool_], FloatArray, FloatArray]:
    """The forward model from the candidates' projections ``proj = cand @ zs.rows`` (K, .):
    the predicted distance of the first ``n`` zones (K, n; meaningless where ``found`` is
    False), ``found`` (K, n), and for every zone the ``gap`` (K, M; the horizontal distance
    from the axis to the zone's nearest bearing in radii: above 1 the cone misses the
    cylinder) and the range from the optical centre to the axis (K, M).

    Counts numpy calls (about a microsecond each): each quantity is one call over
    candidates, pieces and Gauss nodes at once.
    """
    k = proj.shape[0]
    p = zs.pieces
    pc = proj[:, :5 * p].reshape(k, 5, p)
    zc = proj[:, 5 * p:].reshape(k, 4, -1)
    gap = np.maximum(zc[:, 0], zc[:, 1])
    rng = np.hypot(zc[:, 2], zc[:, 3])
    s = pc[:, :2]
    th = np.arcsin(np.minimum(np.maximum(s, -1.0), 1.0))  # theta_lo, -theta_hi
    nodes = _NODES_SUM @ th  # (K, Q + 1, P)
    length = -nodes[:, 0]  # theta_hi - theta_lo >= 0
    d = np.hypot(pc[:, 3], pc[:, 4])  # (K, P)
    inv_d = 1.0 / np.maximum(d, 1.001 * radius_mm)
    q = (radius_mm * inv_d)[:, None]
    # sin(theta) and sin(psi) = sin(theta) R / D at the nodes, stacked: their cosines
    # in one call per operation.
    sines = np.empty((2, k, NODES, p))
    sin_t = np.sin(nodes[:, 1:], out=sines[0])
    sin_p = np.multiply(sin_t, q, out=sines[1])
    cos2 = 1.0 - sines * sines
    cos2_t = cos2[0]
    cos_t, cos_p = np.sqrt(cos2)
    u = cos_p - cos_t * q
    # The weights of a and b at the nodes, stacked: g / u and g = cos^2 / (cos_p u).
    weights = np.empty((2, *u.shape))
    g = np.multiply(cos_p, u, out=weights[1])
    np.divide(cos2_t, g, out=g)
    np.divide(g, u, out=weights[0])
    # Where each node lies in its piece (0 at lo, 1 at hi): psi_node - psi_lo over width.
    psi_lo = np.arcsin(np.minimum(np.maximum(s[:, 0] * q[:, 0], -1.0), 1.0))[:, None]
    frac = np.arcsin(sin_p) - psi_lo
    if k == TILE:
        frac *= zs.tiled_inv_width
        c0, c1, c2 = zs.poly  # (2, K, Q, P): a's and b's
    else:
        frac *= zs.inv_width
        c0, c1, c2 = zs.poly[:, :, :1]  # broadcast over the candidates
    w = (c0 + (c1 + c2 * frac) * frac) * weights
    sums = _W @ w  # (2, K, P): a, b
    front = (pc[:, 2] > 0.0) * length
    sums[0] *= front
    sums[1] *= front * d
    if zs.starts is not None:
        sums = np.add.reduceat(sums, zs.starts, axis=2)
    den, num = sums
    found = den > 0.0
    r = num / np.where(found, den, 1.0) * zs.scale
    return r, found, gap, rng
