"""A person as two legs: the body model ``best`` fits when the target is person-sized.

A configured target radius of a person (``target_radius_mm`` >= :data:`MIN_PERSON_RADIUS_MM`,
e.g. the walk scenarios' 150 mm) says "a person", but the sensors, 500 mm above the floor,
mostly see the legs: two columns about 13 cm thick standing side by side or one behind the
other, with a gap between them, and the torso only in the top rows of a far zone grid.
One 150 mm cylinder fitted to that reads the legs' near surface as its own and puts the
person 60-150 mm too far from the sensors (``walk-legs``), whatever range excess the rig
learner settles on (the best constant one left 74 mm).

:class:`LegsModel` is the zones' forward model for two vertical cylinders of
:data:`LEG_RADIUS_MM` at ``m + v`` and ``m - v`` (``m`` the point midway between them: the
position reported; ``v`` half the leg-to-leg vector, free in direction and length, held
near :data:`LEG_SPACING_MM` apart by a prior). Per zone it is :mod:`tracking.model`'s
sampled return: each sub-ray column meets the nearer leg (the other is hidden behind it),
weights ``cos(i) / r^2``, the signal-weighted mean range, the axial factor. Zones the legs
do not reach pull by their miss distance; clean zones that saw nothing push the legs out
of them. :meth:`LegsModel.fit` is Gauss-Newton on ``(m, v)`` from several starting leg
directions at once (one vectorised model call per iteration for all of them), with
Tukey's biweight (a zone that sees the torso above the legs is an outlier), and keeps the
best. The estimator reports the legs while they have explained the zones better than the
cylinder over the last twenty frames or so (:meth:`LegsModel.prefer`,
:attr:`tracking.best.BestConfig.legs_cost_ratio`), so a person-sized cylinder (the
``walk`` scenario) stays a cylinder, and the rig learner, which learns from the reported
fit's residuals, sees one model's frame after frame.

The leg sizes are assumptions about an adult (about 13 cm across at knee height, feet
about 19 cm apart, centre to centre); the simulator's person uses the same ones
(``drivers/sim/targets.py``), so a real person's legs will differ by a few centimetres:
the spacing is fitted, the radius is not.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from tracking.geometry import DistanceModel, SensorPose
from tracking.layout import ZoneLayout
from tracking.model import ZoneModel

FloatArray = NDArray[np.float64]

MIN_PERSON_RADIUS_MM = 100.0
"""A configured target radius from this up is a person (the paper's foam is 50 mm)."""
LEG_RADIUS_MM = 65.0
"""A trousered adult leg at knee height (assumption)."""
LEG_SPACING_MM = 190.0
"""Centre-to-centre distance of the legs standing (assumption); the fit moves it."""
SPACING_SIGMA_MM = 60.0
"""Prior standard deviation of the leg spacing (a stride moves the legs farther apart)."""
SUBRAYS_PER_AXIS = 8
"""Sub-rays per zone axis: a 65 mm leg at 1 m is 7.5 degrees wide, one 8x8 zone; eight
columns per zone keep the model's ripple below a millimetre or two."""
MODEL_FLOOR_MM = 12.0
"""Standard deviation added to each axis of the midpoint's covariance: what the model's
assumptions (leg radius, no torso, no feet) put on a position whatever the noise (the
nominal walk's median error with two legs is 13 mm). Without it the tracker gated a
quarter of a walk's frames out as jumps and 2-sigma covered 0.42-0.77 of the valid ones
on randomised rigs 1-3; with it 0.64-0.77, and 0.82-0.87 of the frames are valid instead
of 0.70-0.81 (mean errors 37-62 mm either way); 20 mm gave more valid frames but larger
errors."""
_STARTS_DEG = (0.0, 60.0, 120.0)
"""Directions of ``v`` the fit starts from (besides the last frame's legs)."""
_H = 1.0
"""Forward-difference step (mm)."""
PREFERENCE_RATE = 0.05
"""Weight of one frame in :attr:`LegsModel.preference` (about twenty frames' memory;
it starts at 0.2, for the cylinder)."""


class LegsFit(NamedTuple):
    x: float
    y: float
    half_spacing: tuple[float, float]
    cov: tuple[float, float, float]
    """c00, c01, c11 of the midpoint (inf: not determined)."""
    cost: float
    """Sum of Tukey's rho (in units of c^2 / 6) over the target zones."""
    residual: FloatArray
    """(n,) normalised residuals of the target zones at the solution."""
    chi2_reduced: float
    residual_all: FloatArray
    """(M,) normalised residuals of the target and the empty zones (no prior)."""
    jacobian: FloatArray
    """(2, M) their derivatives by the midpoint's x and y, the legs held (per mm)."""
    weight: FloatArray
    """(M,) the biweight at the solution (0: an outlier, e.g. a zone seeing the torso)."""


def tukey_cost(res: FloatArray, c: float) -> float:
    """Sum of Tukey's biweight rho over ``res`` (each zone at most 1)."""
    u = np.minimum(np.abs(res) / c, 1.0)
    return float(np.sum(1.0 - (1.0 - u * u) ** 3))


def shape_cost(residual: FloatArray, n: int, c: float) -> float:
    """Biweight cost of a fit's residuals (``n`` target zones, then empty ones) with the
    target zones' median removed: what the shape explains, whatever range excess the
    readings were corrected by (the rig learner learns it from the model in use, so the
    raw costs would favour whichever model it has been following)."""
    target = residual[:n]
    return tukey_cost(target - float(np.median(target)), c) + tukey_cost(residual[n:], c)


class LegsModel:
    """Two legs' zone returns for one rig (both sensors' zones fused as in ``best``)."""

    def __init__(self, sensors: tuple[SensorPose, ...], resolution: int,
                 layouts: list[ZoneLayout], distance_model: DistanceModel,
                 leg_radius_mm: float = LEG_RADIUS_MM) -> None:
        level = all(p.pitch_deg == 0.0 and p.roll_deg == 0.0 for p in sensors)
        self.model = ZoneModel.concat(
            [ZoneModel.build(p, resolution, SUBRAYS_PER_AXIS, None, lay, columns=level)
             for p, lay in zip(sensors, layouts, strict=True)])
        self.axial = distance_model == "axial"
        self.radius = leg_radius_mm
        self._last_v: tuple[float, float] | None = None
        self.preference = 0.2
        """Running mean (rate :data:`PREFERENCE_RATE`) of the log of the legs' cost over the
        cylinder's: the choice between the two follows it, not each frame's own ratio, so
        that the rig learner sees one model's residuals frame after frame."""
        self._subsets: dict[bytes, ZoneModel] = {}

    def _subset(self, zones: NDArray[np.intp]) -> ZoneModel:
        key = zones.tobytes()
        found = self._subsets.get(key)
        if found is None:
            if len(self._subsets) > 256:
                self._subsets.clear()
            found = self._subsets[key] = self.model.subset(zones)
        return found

    def returns(self, sub: ZoneModel, q: FloatArray
                ) -> tuple[FloatArray, NDArray[np.bool_], FloatArray, FloatArray]:
        """For candidates ``q`` (K, 4) rows ``[mx, my, vx, vy]``: predicted distance of
        each zone (K, M; meaningless where not found), found (K, M), the miss distance of
        the zone's nearest sub-ray column outside both legs (K, M; negative: inside one)
        and the range from the zone's sensor to the nearer leg's axis (K, M)."""
        r = self.radius
        legs = np.stack([q[:, :2] + q[:, 2:], q[:, :2] - q[:, 2:]], axis=1)  # (K, 2, 2)
        oc = sub.origin_xy[None, None, :, None, :] - legs[:, :, None, None, :]
        proj = np.einsum("mcd,klmzd->klmc", sub.e_xy, oc)  # (K, 2, M, C)
        miss2 = np.einsum("klmzd,klmzd->klmz", oc, oc) - proj * proj
        half = np.sqrt(np.maximum(r * r - miss2, 0.0))
        t_h = -proj - half
        hit = (miss2 < r * r) & (t_h > 0)
        t = np.where(hit, t_h, np.inf)
        first = t[:, 0] <= t[:, 1]  # each column meets the nearer leg
        t_near = np.where(first, t[:, 0], t[:, 1])
        half_near = np.where(first, half[:, 0], half[:, 1])
        seen = np.isfinite(t_near)
        inv_t = np.where(seen, 1.0 / np.where(seen, t_near, 1.0), 0.0)
        hw = half_near * inv_t
        sw = np.sum(hw * inv_t * sub.a[None], axis=-1)
        swt = np.sum(hw * sub.b[None], axis=-1)
        found = sw > 0
        pred = swt / np.where(found, sw, 1.0)
        if self.axial:
            pred = pred * sub.cos_centre[None]
        ahead = np.where(proj < 0, np.sqrt(np.maximum(miss2, 0.0)), np.inf)
        miss = np.minimum(ahead.min(axis=(1, 3)), 2000.0) - r  # none ahead: far
        rng = np.sqrt(np.einsum("klmzd,klmzd->klm", oc, oc)[..., ]).min(axis=1)
        return pred, found, miss, rng

    def residuals(self, sub: ZoneModel, n: int, obs: FloatArray, inv_sigma: FloatArray,
                  free: FloatArray, q: FloatArray, empty_sigma_mm: float) -> FloatArray:
        """Normalised residuals (K, M + 1): the ``n`` target zones (a zone the legs miss
        pulls by its miss distance), the empty zones (pushed out beyond their free
        share), the spacing prior."""
        pred, found, miss, rng = self.returns(sub, q)
        res = np.where(found[:, :n], (obs - pred[:, :n]) * inv_sigma,
                       -(np.maximum(miss[:, :n], 0.0) + 30.0) * inv_sigma)
        depth = np.maximum(-miss[:, n:], 0.0)
        empty = np.minimum(free * rng[:, n:] - depth, 0.0) * (1.0 / empty_sigma_mm)
        spacing = (2.0 * np.hypot(q[:, 2], q[:, 3]) - LEG_SPACING_MM) / SPACING_SIGMA_MM
        return np.concatenate([res, empty, spacing[:, None]], axis=1)

    def fit(self, zones: NDArray[np.intp], n: int, obs: FloatArray, sigma: FloatArray,
            free: FloatArray, start: tuple[float, float], *, tukey_c: float = 4.685,
            empty_sigma_mm: float = 10.0, iterations: int = 8) -> LegsFit:
        """Gauss-Newton on ``(m, v)`` from the cylinder's position ``start`` and several
        leg directions at once; the start that ends with the lowest biweight cost wins."""
        sub = self._subset(zones)
        inv_sigma = 1.0 / sigma
        half = LEG_SPACING_MM / 2.0
        dirs = [(half * math.cos(math.radians(a)), half * math.sin(math.radians(a)))
                for a in _STARTS_DEG]
        if self._last_v is not None:
            dirs.append(self._last_v)
        s = len(dirs)
        q = np.array([[start[0], start[1], vx, vy] for vx, vy in dirs])
        steps = np.vstack([np.zeros(4), np.eye(4) * _H])  # (5, 4)
        m = zones.shape[0] + 1
        res = np.zeros((s, m))
        jac = np.zeros((s, 4, m))
        for it in range(iterations):
            cand = (q[:, None, :] + steps[None]).reshape(-1, 4)
            all_res = self.residuals(sub, n, obs, inv_sigma, free, cand,
                                     empty_sigma_mm).reshape(s, 5, m)
            res = all_res[:, 0]
            jac = (all_res[:, 1:] - res[:, None]) / _H  # (S, 4, M)
            if it == 0:
                w = 1.5 / np.maximum(np.abs(res), 1.5)  # Huber first
            else:
                u = np.minimum((res / tukey_c) ** 2, 1.0)
                w = (1.0 - u) ** 2
            w[:, -1] = 1.0  # the prior always counts
            jw = jac * w[:, None, :]
            hess = jw @ np.swapaxes(jac, 1, 2) + np.eye(4) * 1e-6
            grad = jw @ res[..., None]
            step = -np.linalg.solve(hess, grad)[..., 0]
            size = np.hypot(step[:, 0], step[:, 1])
            step *= np.minimum(1.0, 100.0 / np.maximum(size, 1e-9))[:, None]
            q = q + step
            if float(np.max(np.abs(step))) < 0.5:
                break
        costs = [tukey_cost(res[k, :n], tukey_c) + tukey_cost(res[k, n:], tukey_c)
                 for k in range(s)]
        k = int(np.argmin(costs))
        u = np.minimum((res[k] / tukey_c) ** 2, 1.0)
        w = (1.0 - u) ** 2
        w[-1] = 1.0
        hess = (jac[k] * w) @ jac[k].T
        rn = res[k, :n]
        kept = int(np.count_nonzero(w[:n]))
        chi2 = float(w[:n] @ (rn * rn)) / max(kept - 4, 1)
        try:
            inv = np.linalg.inv(hess + np.eye(4) * 1e-9) * max(1.0, chi2)
            floor = MODEL_FLOOR_MM * MODEL_FLOOR_MM
            cov = (float(inv[0, 0]) + floor, float(inv[0, 1]), float(inv[1, 1]) + floor)
        except np.linalg.LinAlgError:
            cov = (math.inf, math.inf, math.inf)
        vx, vy = float(q[k, 2]), float(q[k, 3])
        return LegsFit(float(q[k, 0]), float(q[k, 1]), (vx, vy), cov, costs[k], rn, chi2,
                       res[k, :-1].copy(), jac[k, :2, :-1].copy(), w[:-1].copy())

    def continue_from(self, other: LegsModel) -> None:
        """Take over another model's preference and last legs (the same target)."""
        self.preference = other.preference
        self._last_v = other._last_v

    def prefer(self, fit: LegsFit, cylinder_residual: FloatArray, n: int, ratio: float,
               c: float) -> bool:
        """Whether the legs are the model to report, given this frame's fit and the
        cylinder's residuals: the running preference (:func:`shape_cost` of the legs over
        the cylinder's) below ``log(ratio)``. The legs of a fit that is reported start the
        next frame."""
        if not math.isfinite(fit.cost):
            return False
        legs = shape_cost(fit.residual_all, n, c)
        cylinder = shape_cost(cylinder_residual, n, c)
        frame = math.log(max(legs, 1e-3) / max(cylinder, 1e-3))
        self.preference += PREFERENCE_RATE * (min(max(frame, -3.0), 3.0) - self.preference)
        use = self.preference < math.log(ratio)
        if use:
            self._last_v = fit.half_spacing
        return use
