"""Where a simulated target is at time t: still, on a schedule, along waypoints, walking.

A :class:`Trajectory` answers ``at(t_s) -> (label, x_mm, y_mm) | None`` (``None`` while the
target is out of the scene). All randomness is drawn once, from a seed, when the path is
built, so positions are a pure function of time.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

Position = tuple[str | None, float, float]
"""(label, x_mm, y_mm); the label may be None for a target outside any labelled spot."""


class Trajectory:
    """Base class: a target's position over time."""

    def at(self, t_s: float) -> Position | None:
        raise NotImplementedError


@dataclass(frozen=True)
class Still(Trajectory):
    """A target standing at one spot for all time."""

    x_mm: float
    y_mm: float
    label: str | None = None

    def at(self, t_s: float) -> Position | None:
        return (self.label, self.x_mm, self.y_mm)


@dataclass(frozen=True)
class Segment:
    """From ``t0_s`` (inclusive) to ``t1_s`` (exclusive): at (x, y), or absent if ``xy`` is None."""

    t0_s: float
    t1_s: float
    label: str | None
    xy_mm: tuple[float, float] | None


@dataclass(frozen=True)
class Schedule(Trajectory):
    """Piecewise-constant positions, e.g. the paper's 10 s per marked spot."""

    segments: tuple[Segment, ...]

    def at(self, t_s: float) -> Position | None:
        for seg in self.segments:
            if seg.t0_s <= t_s < seg.t1_s:
                if seg.xy_mm is None:
                    return None
                return (seg.label, seg.xy_mm[0], seg.xy_mm[1])
        return None


@dataclass(frozen=True)
class Waypoints(Trajectory):
    """Linear motion through timed points; absent before the first and after the last.

    ``inside`` (x0, y0, x1, y1) is the labelled region: positions inside it get ``label``,
    positions outside get ``None`` (e.g. a person still walking in from the open side).
    """

    times_s: tuple[float, ...]
    xs_mm: tuple[float, ...]
    ys_mm: tuple[float, ...]
    label: str | None = None
    inside: tuple[float, float, float, float] | None = None

    def at(self, t_s: float) -> Position | None:
        if not self.times_s or t_s < self.times_s[0] or t_s > self.times_s[-1]:
            return None
        x = float(np.interp(t_s, self.times_s, self.xs_mm))
        y = float(np.interp(t_s, self.times_s, self.ys_mm))
        label = self.label
        if self.inside is not None:
            x0, y0, x1, y1 = self.inside
            if not (x0 <= x <= x1 and y0 <= y <= y1):
                label = None
        return (label, x, y)


def timed_path(points_mm: Sequence[tuple[float, float]], speed_mm_s: float, t0_s: float = 0.0,
               pauses_s: Sequence[float] | None = None) -> tuple[list[float], list[float],
                                                                   list[float]]:
    """Times, xs and ys for walking through ``points_mm`` at a constant speed.

    ``pauses_s[i]`` (optional) is a stop at point ``i`` before walking on.
    """
    if speed_mm_s <= 0:
        raise ValueError(f"speed_mm_s must be positive, got {speed_mm_s}")
    times, xs, ys = [t0_s], [points_mm[0][0]], [points_mm[0][1]]
    t = t0_s
    for i in range(1, len(points_mm)):
        pause = pauses_s[i - 1] if pauses_s is not None and i - 1 < len(pauses_s) else 0.0
        if pause > 0:
            t += pause
            times.append(t)
            xs.append(xs[-1])
            ys.append(ys[-1])
        (xa, ya), (xb, yb) = points_mm[i - 1], points_mm[i]
        t += math.hypot(xb - xa, yb - ya) / speed_mm_s
        times.append(t)
        xs.append(xb)
        ys.append(yb)
    return times, xs, ys


def random_walk(seed: int, duration_s: float, bounds_mm: tuple[float, float, float, float],
                speed_mm_s: float = 300.0, step_mm: float = 250.0,
                label: str | None = None) -> Waypoints:
    """A smooth-enough random walk inside ``bounds_mm`` (x0, y0, x1, y1), drawn from ``seed``."""
    rng = np.random.default_rng([seed, 0x5A1C])
    x0, y0, x1, y1 = bounds_mm
    points = [(float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))]
    travelled_s = 0.0
    heading = float(rng.uniform(0, 2 * math.pi))
    while travelled_s < duration_s:
        heading += float(rng.normal(0.0, 0.8))
        x = points[-1][0] + step_mm * math.cos(heading)
        y = points[-1][1] + step_mm * math.sin(heading)
        if not (x0 <= x <= x1 and y0 <= y <= y1):  # bounce: turn back toward the middle
            heading = math.atan2((y0 + y1) / 2 - points[-1][1], (x0 + x1) / 2 - points[-1][0])
            x = points[-1][0] + step_mm * math.cos(heading)
            y = points[-1][1] + step_mm * math.sin(heading)
        points.append((min(max(x, x0), x1), min(max(y, y0), y1)))
        travelled_s += step_mm / speed_mm_s
    times, xs, ys = timed_path(points, speed_mm_s)
    return Waypoints(tuple(times), tuple(xs), tuple(ys), label=label)


def person_crossings(seed: int, duration_s: float, frame_mm: tuple[float, float, float, float],
                     speed_mm_s: float = 1000.0, outside_y_mm: float = 1800.0,
                     label: str = "walk") -> Waypoints:
    """A person who repeatedly walks in through the open (+y) side, crosses, and walks out.

    Each visit: enter at a random x beyond the open side, walk to one or two random spots
    inside ``frame_mm`` (x0, y0, x1, y1), pause briefly, leave through the open side, and
    stay away for a moment. Labelled ``label`` inside the frame, ``None`` outside.
    """
    rng = np.random.default_rng([seed, 0x3A1C])
    x0, y0, x1, y1 = frame_mm
    margin = 150.0
    points: list[tuple[float, float]] = []
    pauses: list[float] = []
    t_est = 0.0
    while t_est < duration_s + 5.0:
        enter = (float(rng.uniform(x0, x1)), outside_y_mm)
        inner = [(float(rng.uniform(x0 + margin, x1 - margin)),
                  float(rng.uniform(y0 + margin, y1 - margin)))
                 for _ in range(int(rng.integers(1, 3)))]
        leave = (float(rng.uniform(x0, x1)), outside_y_mm)
        visit = [enter, *inner, leave]
        visit_pauses = [0.0] + [float(rng.uniform(0.5, 2.0)) for _ in inner] + [
            float(rng.uniform(1.0, 3.0))]
        points.extend(visit)
        pauses.extend(visit_pauses)
        length = sum(math.hypot(b[0] - a[0], b[1] - a[1])
                     for a, b in itertools.pairwise(visit))
        t_est += length / speed_mm_s + sum(visit_pauses)
    times, xs, ys = timed_path(points, speed_mm_s, pauses_s=pauses)
    return Waypoints(tuple(times), tuple(xs), tuple(ys), label=label, inside=frame_mm)


EDGE_STOP_S = 0.6
"""How long the demo's target stands at the open side before it goes."""


def demo_walk(seed: int, duration_s: float, frame_mm: tuple[float, float, float, float],
              empty_s: float = 4.0, speed_mm_s: tuple[float, float] = (250.0, 450.0),
              margin_mm: float = 200.0, label: str = "demo") -> Waypoints:
    """The ``serve --sim`` demo: someone carrying the target around the frame.

    The frame is empty for ``empty_s`` (the dashboard's "no target" state, and what the
    service's background model learns from), then the target comes in through the open
    (+y) side, walks from spot to spot at a walking pace with short stops, walks back to
    the open side, and is lifted away there half a second before ``duration_s``. The
    spots keep ``margin_mm`` from the boards, where both sensors see the target well.
    Positions change smoothly (no jumps between frames), and a looping clock restarts on
    the empty frame.
    """
    rng = np.random.default_rng([seed, 0xDE30])
    x0, y0, x1, y1 = frame_mm
    outside = y1 + 60.0  # comes in from just beyond the open side
    edge = y1 - 40.0  # and is taken away standing at it, still inside the frame
    leave_by = duration_s - 0.5 - EDGE_STOP_S

    def next_spot(here: tuple[float, float]) -> tuple[float, float]:
        spot = here
        for _ in range(20):  # a visible walk away, not a shuffle on the spot
            spot = (float(rng.uniform(x0 + margin_mm, x1 - margin_mm)),
                    float(rng.uniform(y0 + margin_mm, y1 - margin_mm)))
            if math.hypot(spot[0] - here[0], spot[1] - here[1]) >= 250.0:
                break
        return spot

    points = [(float(rng.uniform(x0 + margin_mm, x1 - margin_mm)), outside)]
    speeds: list[float] = []
    stops: list[float] = []
    t = empty_s
    while True:
        spot, speed = next_spot(points[-1]), float(rng.uniform(*speed_mm_s))
        walk_s = math.hypot(spot[0] - points[-1][0], spot[1] - points[-1][1]) / speed
        stop_s = float(rng.uniform(0.5, 2.5))
        if stops and t + walk_s + stop_s + (edge - spot[1]) / speed > leave_by:
            break
        points.append(spot)
        speeds.append(speed)
        stops.append(stop_s)
        t += walk_s + stop_s
    # the last stop lasts until it is time to walk to the edge, reached at leave_by
    out_s = (edge - points[-1][1]) / speeds[-1]
    stops[-1] += max(0.0, leave_by - t - out_s)
    points.append((points[-1][0], edge))
    speeds.append(speeds[-1])
    times, xs, ys = [empty_s], [points[0][0]], [points[0][1]]
    for i in range(1, len(points)):
        (xa, ya), (xb, yb) = points[i - 1], points[i]
        times.append(times[-1] + math.hypot(xb - xa, yb - ya) / speeds[i - 1])
        xs.append(xb)
        ys.append(yb)
        if i < len(points) - 1:  # the stop at this spot
            times.append(times[-1] + stops[i - 1])
            xs.append(xb)
            ys.append(yb)
    # a moment standing at the open side before it is lifted away: the tracker's last
    # velocity is then zero, so its coasting stays there instead of running on
    times.append(times[-1] + EDGE_STOP_S)
    xs.append(xs[-1])
    ys.append(ys[-1])
    return Waypoints(tuple(times), tuple(xs), tuple(ys), label=label, inside=frame_mm)
