"""The paper's estimator, exactly as its text describes it: the baseline we must beat.

It reproduces the paper and ignores a sensor's ``mirrored`` (and its zones' directions
altogether: only the smallest distances count).

"The lowest distance value returned by each sensor is then stored ... These three distance
values allow for the mathematical formulation of a triangle, with the distance between the
two sensors as the base"::

    theta = acos((A^2 + C^2 - B^2) / (2 A C))
    x = x1 + A cos(theta),  y = y1 + A sin(theta)

A and B are the smallest distances of sensor one (``rig.sensors[0]``) and sensor two, C the
baseline. "Smallest" is the minimum over *every* zone that reports a target
(``nb_target_detected > 0``), whatever its ``target_status``: the text names no zone subset
and no status check, and the paper's program read ``distance_mm`` without looking at the
status (protocol notes section 9). That program took the minimum of the four anti-diagonal
zones of a 4x4 frame only, and read sensor two's corner zone from sensor one's array; we
follow the text, not those accidents. A zone with no target carries no distance at all, so
it cannot be the minimum.

No radius, no filtering, no background: a target's surface, the frame or the floor,
whichever is nearest, is "the target". When the three lengths make no triangle the cosine
is clamped to [-1, 1] and the result flagged ``no_triangle``.
"""

from __future__ import annotations

import math

import numpy as np

from tracking.frames import ZoneFrame
from tracking.geometry import Rig
from tracking.result import TrackResult, ZoneExplanation

NAME = "paper"


def smallest_distance(frame: ZoneFrame) -> tuple[int, float] | None:
    """Zone index and distance (mm) of the nearest zone with a target, or None."""
    has_target = frame.nb_target_detected > 0
    if not has_target.any():
        return None
    dist = np.where(has_target, frame.distance_mm, np.inf)
    k = int(np.argmin(dist))
    return k, float(dist[k])


def triangulate(a_mm: float, b_mm: float, c_mm: float) -> tuple[float, float, bool]:
    """The paper's law of cosines: target (x, y) relative to sensor one on a +x baseline.

    Returns ``(x_mm, y_mm, is_triangle)``; ``is_triangle`` is False when the cosine had to
    be clamped (or A is 0, which leaves theta undefined and puts the target on sensor one).
    """
    if c_mm <= 0:
        raise ValueError(f"baseline must be positive, got {c_mm} mm")
    if a_mm <= 0:
        return 0.0, 0.0, False
    cos_theta = (a_mm**2 + c_mm**2 - b_mm**2) / (2.0 * a_mm * c_mm)
    ok = -1.0 <= cos_theta <= 1.0
    theta = math.acos(min(1.0, max(-1.0, cos_theta)))
    return a_mm * math.cos(theta), a_mm * math.sin(theta), ok


def estimate(rig: Rig, frames: dict[str, ZoneFrame | None], t_s: float) -> TrackResult:
    """The paper's position for one frame pair (no state: each call stands alone)."""
    if len(rig.sensors) < 2:
        raise ValueError("the paper's estimator needs two sensors")
    one, two = rig.sensors[0], rig.sensors[1]
    zones: dict[str, ZoneExplanation] = {}
    picks: dict[str, tuple[int, float] | None] = {}
    for pose in (one, two):
        frame = frames.get(pose.id)
        if frame is None:
            zones[pose.id] = ZoneExplanation(pose.id, ("missing",) * rig.resolution)
            picks[pose.id] = None
            continue
        pick = smallest_distance(frame)
        picks[pose.id] = pick
        reasons = ["unused" if n > 0 else "status" for n in frame.nb_target_detected]
        if pick is not None:
            reasons[pick[0]] = "used"
        zones[pose.id] = ZoneExplanation(pose.id, tuple(reasons))
    pick_a, pick_b = picks[one.id], picks[two.id]
    if pick_a is None or pick_b is None:
        missing = frames.get(one.id) is None or frames.get(two.id) is None
        return TrackResult.no_target(t_s, NAME, zones, degraded=missing)
    # The paper puts sensor two on sensor one's +x axis; a rotated baseline turns with it.
    phi = math.atan2(two.y_mm - one.y_mm, two.x_mm - one.x_mm)
    u, v, ok = triangulate(pick_a[1], pick_b[1], rig.baseline_mm)
    x = one.x_mm + u * math.cos(phi) - v * math.sin(phi)
    y = one.y_mm + u * math.sin(phi) + v * math.cos(phi)
    return TrackResult(
        t_s=t_s, estimator=NAME, valid=True, x_mm=x, y_mm=y, raw_x_mm=x, raw_y_mm=y,
        quality=1.0 if ok else 0.0, flags=() if ok else ("no_triangle",), zones=zones,
    )
