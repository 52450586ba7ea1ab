"""Zones on the floor plan and who is in them: polygons, membership, occupancy, events.

Pure numpy and standard library. Coordinates are the tracking frame's (mm, ``contracts.md``);
times are seconds on any one clock the caller keeps to (the service uses Unix time).

Kinds
-----
``presence``  occupied while a track is in it (the usual zone: "desk", "sofa").
``entry``     occupied like a presence zone, and also a gate: once any entry zone exists, a
              track must have been inside one before a presence zone counts it, so a
              position that pops up in the middle of the room (a ghost) occupies nothing.
``exclusion`` never occupied; a track inside one is suppressed, as if it were not seen,
              for every other zone (a curtain, a fan, a mirror that fools the sensors).

Membership rule
---------------
A position is a disc: the estimate's centre and its 1-sigma radius ``sigma_mm`` (the
tracking reports the largest standard deviation of its covariance, so the disc covers the
1-sigma error ellipse). A track *enters* a zone when at least half of that disc
(:data:`MOSTLY_INSIDE`) lies inside the polygon, and *stays* while at least half of it lies
inside the polygon grown by ``margin_mm`` (hysteresis: noise smaller than the margin cannot
make a zone flap). The fraction is measured on :data:`DISC_SAMPLES` points spread evenly
over the disc's area. An estimate too uncertain to be placed mostly inside a zone does not
enter it; one without a sigma counts as a point.

A track that is no longer seen (the tracker lost it, or an exclusion zone suppresses it)
while it is in a zone is *held* there for ``hold_s`` seconds, then leaves: a person sitting
still whom the sensors stop seeing keeps the zone occupied for that long. A track seen
outside the grown polygon leaves at once. A zone is ``occupied`` while it has a member
seen inside, ``held`` while all its members are held, else ``empty``.

Events
------
Per zone and track ``entered`` / ``left``; per zone ``occupied`` (first member) /
``cleared`` (last member gone). Each carries the time, zone, track, a machine-readable
``cause`` and a sentence saying why. For one zone and track, ``entered`` and ``left``
strictly alternate, starting with ``entered``; for one zone, ``occupied`` and ``cleared``
do the same.

Tracks
------
Zones work on tracks with ids. :class:`TrackLinker` gives positions that come without ids
(today's single-target tracker) an id that survives a short loss: a position close to
where a track was lost, soon enough, continues that track, so a held zone and an entry
zone's admission carry over.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from tracking.geometry import FOV_DEG, Rig

FloatArray = NDArray[np.float64]
ZoneKind = Literal["presence", "entry", "exclusion"]
ZONE_KINDS: tuple[ZoneKind, ...] = ("presence", "entry", "exclusion")
EventKind = Literal["entered", "left", "occupied", "cleared"]
EVENT_KINDS: tuple[EventKind, ...] = ("entered", "left", "occupied", "cleared")
StateName = Literal["empty", "occupied", "held"]

DEFAULT_MARGIN_MM = 50.0
"""Hysteresis band: about one target radius, several times the ``best`` estimate's noise."""
DEFAULT_HOLD_S = 2.0
"""How long a lost track keeps a zone occupied unless configured otherwise."""
MOSTLY_INSIDE = 0.5
"""Share of the 1-sigma disc that must lie inside for a track to count as in a zone."""
DISC_SAMPLES = 64
"""Points over the disc's area used to measure that share (1/64 resolution)."""
MAX_RANGE_MM = 3500.0
"""The VL53L7CX's longest range (ST: up to 350 cm): the far edge of what a sensor sees."""
MAX_POINTS = 64
"""Corners per zone polygon (a floor-plan zone needs a handful)."""
MAX_COORD_MM = 1_000_000.0
"""A kilometre: anything farther is a typing mistake (and would overflow the geometry)."""


# -- polygons ---------------------------------------------------------------------------


def polygon_problem(points_mm: Sequence[Sequence[float]]) -> str | None:
    """What is wrong with ``points_mm`` as a zone outline, or None for a simple polygon.

    ``points_mm`` is a sequence of (x, y) corners in order around the outline (either
    direction), not repeating the first at the end. The message says what to change.
    """
    n = len(points_mm)
    if n < 3:
        return f"has {n} point{'s' if n != 1 else ''}; a zone needs at least 3 corners"
    if n > MAX_POINTS:
        return f"has {n} points; at most {MAX_POINTS} corners are allowed"
    pts = np.asarray(points_mm, dtype=np.float64)
    if pts.shape != (n, 2):
        return "every point must be a pair [x_mm, y_mm]"
    if not np.all(np.isfinite(pts)):
        return "every coordinate must be a finite number of millimetres"
    if np.any(np.abs(pts) > MAX_COORD_MM):
        return f"coordinates must lie within ±{MAX_COORD_MM:.0f} mm of sensor left"
    nxt = np.roll(pts, -1, axis=0)
    for i in range(n):
        if np.allclose(pts[i], nxt[i], atol=1e-6):
            return (f"corners {i + 1} and {(i + 1) % n + 1} are the same point; remove one "
                    "of them")
    if np.linalg.matrix_rank(pts - pts.mean(axis=0), tol=1e-6) < 2:
        return "its corners lie on one line: the zone has no area"
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue  # neighbours share a corner
            if _segments_touch(pts[i], nxt[i], pts[j], nxt[j]):
                return (f"edges {i + 1} and {j + 1} cross (corners {i + 1}-{(i + 1) % n + 1} "
                        f"and {j + 1}-{(j + 1) % n + 1}): the outline must not cross itself; "
                        "list the corners in order around the zone")
    if abs(polygon_area_mm2(pts)) < 1.0:
        return "it encloses less than 1 mm²: draw a larger zone"
    return None


def polygon_area_mm2(points_mm: FloatArray) -> float:
    """Signed area by the shoelace formula (positive counter-clockwise), mm^2."""
    x, y = points_mm[:, 0], points_mm[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _cross(o: FloatArray, a: FloatArray, b: FloatArray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _segments_touch(p1: FloatArray, p2: FloatArray, q1: FloatArray, q2: FloatArray) -> bool:
    """True when segments p1-p2 and q1-q2 share any point (crossing, touching, overlapping)."""
    d1, d2 = _cross(q1, q2, p1), _cross(q1, q2, p2)
    d3, d4 = _cross(p1, p2, q1), _cross(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and d1 != 0 and d2 != 0 and ((d3 > 0) != (d4 > 0)) \
            and d3 != 0 and d4 != 0:
        return True

    def on(a: FloatArray, b: FloatArray, c: FloatArray, d: float) -> bool:
        return abs(d) < 1e-9 and min(a[0], b[0]) - 1e-9 <= c[0] <= max(a[0], b[0]) + 1e-9 \
            and min(a[1], b[1]) - 1e-9 <= c[1] <= max(a[1], b[1]) + 1e-9

    return on(q1, q2, p1, d1) or on(q1, q2, p2, d2) or on(p1, p2, q1, d3) or on(p1, p2, q2, d4)


class PolygonSet:
    """Several polygons' edges stacked, for vectorised membership of many points at once.

    ``polygons`` are arrays of shape (n_i, 3+, 2) corners in order. :meth:`signed_distance`
    gives every point's distance to every polygon's outline, negative inside.
    """

    def __init__(self, polygons: Sequence[FloatArray]) -> None:
        self.count = len(polygons)
        self._polygons = [np.asarray(p, dtype=np.float64) for p in polygons]
        self._edges = _Edges(self._polygons)
        self._each: list[_Edges] = []

    def signed_distance(self, points_mm: FloatArray) -> FloatArray:
        """Distance from each point to each polygon's outline, mm, negative inside.

        ``points_mm`` shape (N, 2); returns shape (N, polygons).
        """
        pts = np.asarray(points_mm, dtype=np.float64).reshape(-1, 2)
        if self.count == 0:
            return np.zeros((len(pts), 0))
        return self._edges.signed_distance(pts)

    def signed_distance_to(self, points_mm: FloatArray, index: int) -> FloatArray:
        """Like :meth:`signed_distance` for polygon ``index`` alone, shape (N,)."""
        if not self._each:
            self._each = [_Edges([p]) for p in self._polygons]
        return self._each[index].signed_distance(points_mm)[:, 0]


class _Edges:
    """The edges of some polygons, laid out for the vectorised distance and crossing test."""

    def __init__(self, polygons: Sequence[FloatArray]) -> None:
        if not polygons:
            return
        a = np.concatenate(polygons)
        b = np.concatenate([np.roll(p, -1, axis=0) for p in polygons])
        self.starts = np.cumsum([0] + [len(p) for p in polygons[:-1]]).astype(np.intp)
        self.ax, self.ay, self.by = a[:, 0], a[:, 1], b[:, 1]
        self.dx, self.dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
        self.inv_len2 = 1.0 / np.maximum(self.dx * self.dx + self.dy * self.dy, 1e-12)
        # for the crossing test: x where each edge meets a horizontal line
        self.slope = np.divide(self.dx, self.dy, out=np.zeros_like(self.dy),
                               where=self.dy != 0)

    def signed_distance(self, pts: FloatArray) -> FloatArray:
        px, py = pts[:, 0:1], pts[:, 1:2]
        wx, wy = px - self.ax, py - self.ay                              # (N, E)
        t = np.clip((wx * self.dx + wy * self.dy) * self.inv_len2, 0.0, 1.0)
        ex, ey = wx - t * self.dx, wy - t * self.dy
        dist = np.sqrt(np.minimum.reduceat(ex * ex + ey * ey, self.starts, axis=1))
        # even-odd rule: count edges crossed by a ray from the point toward +x
        crossed = ((self.ay > py) != (self.by > py)) & (px < self.ax + wy * self.slope)
        odd = np.add.reduceat(crossed, self.starts, axis=1, dtype=np.int32) & 1
        return np.where(odd == 1, -dist, dist)


def _disc_unit_samples(n: int = DISC_SAMPLES) -> FloatArray:
    """``n`` points spread evenly over the unit disc's area (Vogel's sunflower), (n, 2)."""
    k = np.arange(n, dtype=np.float64)
    r = np.sqrt((k + 0.5) / n)
    theta = k * math.pi * (3.0 - math.sqrt(5.0))  # the golden angle
    return np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)


_UNIT_DISC = _disc_unit_samples()


def disc_fractions(polygons: PolygonSet, centres_mm: FloatArray, sigmas_mm: FloatArray,
                   grow_mm: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Share of each disc inside each polygon, and inside each polygon grown by ``grow_mm``.

    ``centres_mm`` (T, 2), ``sigmas_mm`` (T,) (0 or NaN: a point), ``grow_mm`` (Z,) per
    polygon. Returns two arrays of shape (T, Z) with values in [0, 1].

    The signed distance d of a disc's centre settles most pairs at once (it changes by at
    most the distance moved): the disc is wholly inside the polygon when d <= -sigma and
    wholly outside when d >= sigma, and likewise for the grown polygon with d - grow. Only
    discs that straddle an outline are sampled, so the cost stays small with many zones.
    """
    centres = np.asarray(centres_mm, dtype=np.float64).reshape(-1, 2)
    sig = np.asarray(sigmas_mm, dtype=np.float64).reshape(-1, 1)
    sig = np.where(sig > 0, sig, 0.0)  # NaN and negative: a point
    grow = np.asarray(grow_mm, dtype=np.float64).reshape(1, -1)
    d = polygons.signed_distance(centres)                                     # (T, Z)
    inside = (d <= -sig).astype(np.float64)
    grown = (d - grow <= -sig).astype(np.float64)
    straddles = ((d > -sig) & (d < sig)) | ((d - grow > -sig) & (d - grow < sig))
    for t, z in zip(*np.nonzero(straddles), strict=True):
        sd = polygons.signed_distance_to(centres[t] + sig[t, 0] * _UNIT_DISC, int(z))
        inside[t, z] = np.count_nonzero(sd <= 0.0) / len(sd)
        grown[t, z] = np.count_nonzero(sd <= grow[0, z]) / len(sd)
    return inside, grown


# -- what the sensors can see ------------------------------------------------------------


def field_of_view_polygon(x_mm: float, y_mm: float, yaw_deg: float,
                          range_mm: float = MAX_RANGE_MM, steps: int = 12) -> FloatArray:
    """A sensor's horizontal field of view as a polygon: its apex and an arc, (steps+2, 2)."""
    angles = np.radians(yaw_deg + np.linspace(-FOV_DEG / 2.0, FOV_DEG / 2.0, steps + 1))
    arc = np.stack([x_mm + range_mm * np.cos(angles), y_mm + range_mm * np.sin(angles)], 1)
    return np.vstack([[x_mm, y_mm], arc])


def polygons_overlap(a_mm: FloatArray, b_mm: FloatArray) -> bool:
    """True when two simple polygons share any area or outline point."""
    a, b = np.asarray(a_mm, dtype=np.float64), np.asarray(b_mm, dtype=np.float64)
    pair = PolygonSet([a, b])
    if np.any(pair.signed_distance(a)[:, 1] <= 0) or np.any(pair.signed_distance(b)[:, 0] <= 0):
        return True
    an, bn = np.roll(a, -1, axis=0), np.roll(b, -1, axis=0)
    return any(_segments_touch(a[i], an[i], b[j], bn[j])
               for i in range(len(a)) for j in range(len(b)))


def visible_to_rig(points_mm: Sequence[Sequence[float]], rig: Rig,
                   range_mm: float = MAX_RANGE_MM) -> bool:
    """True when some part of the polygon lies in at least one sensor's field of view."""
    poly = np.asarray(points_mm, dtype=np.float64)
    return any(polygons_overlap(poly, field_of_view_polygon(s.x_mm, s.y_mm, s.yaw_deg,
                                                            range_mm))
               for s in rig.sensors)


# -- zones, tracks, events ---------------------------------------------------------------


@dataclass(frozen=True)
class Zone:
    """One zone: a simple polygon (mm, corners in order) with its kind and tuning."""

    id: str
    name: str
    kind: ZoneKind
    points_mm: tuple[tuple[float, float], ...]
    margin_mm: float = DEFAULT_MARGIN_MM
    hold_s: float = DEFAULT_HOLD_S

    def __post_init__(self) -> None:
        if self.kind not in ZONE_KINDS:
            raise ValueError(f"zone {self.id!r}: kind {self.kind!r}; choose one of "
                             f"{', '.join(ZONE_KINDS)}")
        problem = polygon_problem(self.points_mm)
        if problem:
            raise ValueError(f"zone {self.id!r}: points_mm {problem}")
        if not (math.isfinite(self.margin_mm) and self.margin_mm >= 0):
            raise ValueError(f"zone {self.id!r}: margin_mm must be 0 or more")
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0):
            raise ValueError(f"zone {self.id!r}: hold_s must be 0 or more")

    def same_area(self, other: Zone) -> bool:
        """True when ``other`` covers the same ground with the same kind (state carries over)."""
        return self.kind == other.kind and self.points_mm == other.points_mm


@dataclass(frozen=True)
class Observation:
    """One track's position now: centre (mm) and 1-sigma radius (mm; None: a point)."""

    track: int
    x_mm: float
    y_mm: float
    sigma_mm: float | None = None


@dataclass(frozen=True)
class ZoneEvent:
    """A change of one zone's occupancy, and why (``cause`` for machines, ``reason`` for people)."""

    t_s: float
    zone_id: str
    kind: EventKind
    track: int | None
    cause: str
    reason: str


@dataclass(frozen=True)
class ZoneState:
    """One zone now. ``tracks`` are members seen inside, ``held`` members lost inside,
    ``waiting`` tracks inside a presence zone that have not passed an entry zone,
    ``suppressed`` tracks an exclusion zone hides. ``reason`` explains the last change."""

    zone_id: str
    kind: ZoneKind
    state: StateName
    tracks: tuple[int, ...] = ()
    held: tuple[int, ...] = ()
    waiting: tuple[int, ...] = ()
    suppressed: tuple[int, ...] = ()
    since_t_s: float | None = None
    reason: str = "no track has been in this zone"

    @property
    def occupied(self) -> bool:
        return self.state != "empty"


CAUSES = ("inside", "outside", "hold_expired", "zone_changed", "zone_removed", "stopped",
          "restart")
"""Every event ``cause``: why a track entered (``inside``) or left, or the zone changed."""


@dataclass
class _Member:
    """A track that is in a zone: seen inside at ``last_seen_s``, or held since then."""

    track: int
    last_seen_s: float
    held: bool = False


@dataclass
class _ZoneRuntime:
    zone: Zone
    members: dict[int, _Member] = field(default_factory=dict)
    waiting: tuple[int, ...] = ()
    suppressed: tuple[int, ...] = ()
    since_t_s: float | None = None
    reason: str = "no track has been in this zone"
    state: StateName = "empty"
    view: ZoneState | None = None
    """The last :class:`ZoneState` built; None once anything it shows has changed."""


def _pct(share: float) -> str:
    return f"{round(100 * share)}%"


def _sigma_text(sigma_mm: float | None) -> str:
    if sigma_mm is None or not math.isfinite(sigma_mm) or sigma_mm <= 0:
        return "its position"
    return f"its 1σ disc (σ {sigma_mm:.0f} mm)"


class ZoneEngine:
    """Every zone's occupancy state machine, fed one set of observations per moment.

    :meth:`update` takes the tracks seen now and returns the events that happened;
    :meth:`states` says where each zone stands. Zones may be replaced at any time
    (:meth:`set_zones`): an unchanged zone keeps its state.
    """

    def __init__(self, zones: Iterable[Zone] = ()) -> None:
        self._zones: dict[str, _ZoneRuntime] = {}
        self._admitted: set[int] = set()
        self._last_t_s: float | None = None
        self.set_zones(list(zones), None)

    @property
    def zones(self) -> tuple[Zone, ...]:
        return tuple(rt.zone for rt in self._zones.values())

    @property
    def longest_hold_s(self) -> float:
        return max((rt.zone.hold_s for rt in self._zones.values()), default=0.0)

    def set_zones(self, zones: Sequence[Zone], t_s: float | None) -> list[ZoneEvent]:
        """Replace the zones; a zone whose area and kind are unchanged keeps its state.

        A removed or redrawn zone's members leave and, if it was occupied, it clears (cause
        ``zone_removed`` / ``zone_changed``); a redrawn zone is evaluated afresh next update.
        """
        ids = [z.id for z in zones]
        dup = next((i for i in ids if ids.count(i) > 1), None)
        if dup is not None:
            raise ValueError(f"zone id {dup!r} is used twice; each zone needs its own id")
        when = t_s if t_s is not None else (self._last_t_s or 0.0)
        events: list[ZoneEvent] = []
        new: dict[str, _ZoneRuntime] = {}
        by_id = {z.id: z for z in zones}
        for zid, rt in self._zones.items():
            zone = by_id.get(zid)
            if zone is not None and zone.same_area(rt.zone):
                continue
            cause = "zone_removed" if zone is None else "zone_changed"
            text = "the zone was removed" if zone is None else "the zone was redrawn"
            events += self._end_all(rt, when, cause, text)
        for zone in zones:
            old = self._zones.get(zone.id)
            if old is not None and zone.same_area(old.zone):
                old.zone = zone
                new[zone.id] = old
            else:
                new[zone.id] = _ZoneRuntime(zone)
        self._zones = new
        self._order = sorted(new.values(), key=lambda rt: _KIND_ORDER[rt.zone.kind])
        self._geometry = PolygonSet([np.asarray(rt.zone.points_mm) for rt in self._order])
        self._margins = np.array([rt.zone.margin_mm for rt in self._order])
        self._gated = any(rt.zone.kind == "entry" for rt in self._order)
        return events

    def stop(self, t_s: float, reason: str = "the service stopped") -> list[ZoneEvent]:
        """Every member leaves and every occupied zone clears (cause ``stopped``)."""
        events: list[ZoneEvent] = []
        for rt in self._order:
            events += self._end_all(rt, t_s, "stopped", reason)
        return events

    def _end_all(self, rt: _ZoneRuntime, t_s: float, cause: str, text: str) -> list[ZoneEvent]:
        events = [ZoneEvent(t_s, rt.zone.id, "left", m.track, cause,
                            f"track {m.track} left: {text}") for m in rt.members.values()]
        if rt.members:
            last = next(reversed(rt.members))
            events.append(ZoneEvent(t_s, rt.zone.id, "cleared", last, cause,
                                    f"cleared: {text}"))
            rt.reason = f"cleared: {text}"
            rt.since_t_s = t_s
        rt.members.clear()
        rt.state = "empty"
        rt.view = None
        return events

    def update(self, t_s: float, observations: Sequence[Observation]) -> list[ZoneEvent]:
        """Fold in the tracks seen at ``t_s`` (each track at most once); the events, in order.

        Zones are evaluated exclusions first (they decide which tracks are suppressed), then
        entry zones (they admit tracks), then presence zones.
        """
        self._last_t_s = t_s
        events: list[ZoneEvent] = []
        if not self._order:
            return events
        obs = list(observations)
        if obs:
            centres = np.array([[o.x_mm, o.y_mm] for o in obs], dtype=np.float64)
            sigmas = np.array([np.nan if o.sigma_mm is None else o.sigma_mm for o in obs])
            inside, grown = disc_fractions(self._geometry, centres, sigmas, self._margins)
        else:
            inside = grown = np.zeros((0, len(self._order)))
        suppressed: dict[int, str] = {}
        reached = np.any(inside >= MOSTLY_INSIDE, axis=0)
        for z, rt in enumerate(self._order):
            kind = rt.zone.kind
            if not (reached[z] or rt.members or rt.waiting or rt.suppressed):
                continue  # nobody in it before or now: nothing can change
            if kind == "exclusion":
                self._update_exclusion(rt, t_s, obs, inside[:, z], grown[:, z], suppressed)
                continue
            if kind == "entry":
                for i, o in enumerate(obs):
                    if o.track not in suppressed and inside[i, z] >= MOSTLY_INSIDE:
                        self._admitted.add(o.track)
            events += self._update_zone(rt, t_s, obs, inside[:, z], grown[:, z], suppressed)
        return events

    def _update_exclusion(self, rt: _ZoneRuntime, t_s: float, obs: list[Observation],
                          inside: FloatArray, grown: FloatArray,
                          suppressed: dict[int, str]) -> None:
        """Suppress tracks mostly inside (hysteresis as for membership); never occupied."""
        before = set(rt.suppressed)
        now: list[int] = []
        for i, o in enumerate(obs):
            keep = grown[i] >= MOSTLY_INSIDE if o.track in before else inside[i] >= MOSTLY_INSIDE
            if keep:
                now.append(o.track)
                suppressed.setdefault(o.track, rt.zone.id)
        if set(now) != before:
            rt.since_t_s, rt.view = t_s, None
            rt.reason = (f"suppressing track {', '.join(map(str, now))}: inside this exclusion "
                         "zone, so no other zone counts it" if now else
                         "no track inside: nothing suppressed")
        rt.suppressed = tuple(now)

    def _update_zone(self, rt: _ZoneRuntime, t_s: float, obs: list[Observation],
                     inside: FloatArray, grown: FloatArray,
                     suppressed: dict[int, str]) -> list[ZoneEvent]:
        """One presence or entry zone: members leave, are held or stay; tracks enter."""
        zone = rt.zone
        events: list[ZoneEvent] = []
        had_members = bool(rt.members)
        reason: str | None = None
        seen = {o.track: i for i, o in enumerate(obs) if o.track not in suppressed}
        for track, member in list(rt.members.items()):
            i = seen.get(track)
            if i is not None and grown[i] >= MOSTLY_INSIDE:
                if member.held:
                    reason = f"track {track} seen inside again"
                member.last_seen_s, member.held = t_s, False
                continue
            why = (f"suppressed by exclusion zone {suppressed[track]!r}"
                   if track in suppressed else "not seen")
            if i is not None:  # seen, beyond the polygon plus its margin
                text = (f"track {track} left: only {_pct(grown[i])} of "
                        f"{_sigma_text(obs[i].sigma_mm)} within the zone plus its "
                        f"{zone.margin_mm:g} mm margin")
                cause = "outside"
            elif t_s - member.last_seen_s > zone.hold_s:
                text = (f"track {track} left: {why} for {t_s - member.last_seen_s:.1f} s, "
                        f"longer than hold_s {zone.hold_s:g} s")
                cause = "hold_expired"
            else:
                if not member.held:
                    reason = f"track {track} {why} inside; held for up to {zone.hold_s:g} s"
                member.held = True
                continue
            del rt.members[track]
            events.append(ZoneEvent(t_s, zone.id, "left", track, cause, text))
            reason = text
        waiting = []
        for track, i in seen.items():
            if track in rt.members or inside[i] < MOSTLY_INSIDE:
                continue
            if zone.kind == "presence" and not self.admitted(track):
                waiting.append(track)
                continue
            text = (f"track {track} entered: {_pct(inside[i])} of "
                    f"{_sigma_text(obs[i].sigma_mm)} inside the zone")
            rt.members[track] = _Member(track, t_s)
            events.append(ZoneEvent(t_s, zone.id, "entered", track, "inside", text))
            reason = text
        if not had_members and rt.members:
            first = events[-1]
            events.append(ZoneEvent(t_s, zone.id, "occupied", first.track, first.cause,
                                    f"occupied: {first.reason}"))
            reason = events[-1].reason
        elif had_members and not rt.members:
            last = events[-1]
            events.append(ZoneEvent(t_s, zone.id, "cleared", last.track, last.cause,
                                    f"cleared: {last.reason}"))
            reason = events[-1].reason
        if tuple(waiting) != rt.waiting:
            rt.view = None
            if waiting and not rt.members:
                reason = (f"track {', '.join(map(str, waiting))} inside but not counted: it "
                          "has not passed through an entry zone")
        rt.waiting = tuple(waiting)
        state: StateName = "empty"
        if rt.members:
            state = "held" if all(m.held for m in rt.members.values()) else "occupied"
        if reason is not None:
            rt.reason = reason
        if reason is not None or state != rt.state:
            rt.since_t_s, rt.view = t_s, None
        rt.state = state
        return events

    def states(self) -> tuple[ZoneState, ...]:
        """Every zone's state, in the order the zones were given (an unchanged zone's
        :class:`ZoneState` is the same object as last time)."""
        for rt in self._zones.values():
            if rt.view is None:
                rt.view = ZoneState(
                    zone_id=rt.zone.id, kind=rt.zone.kind, state=rt.state,
                    tracks=tuple(t for t, m in rt.members.items() if not m.held),
                    held=tuple(t for t, m in rt.members.items() if m.held),
                    waiting=rt.waiting, suppressed=rt.suppressed, since_t_s=rt.since_t_s,
                    reason=rt.reason)
        return tuple(rt.view for rt in self._zones.values() if rt.view is not None)

    def admitted(self, track: int) -> bool:
        """True when ``track`` may occupy presence zones (passed an entry zone, or none exist)."""
        return not self._gated or track in self._admitted

    def forget_tracks(self, alive: Iterable[int]) -> None:
        """Drop admission of tracks that no longer exist (keeps memory bounded)."""
        keep = set(alive) | {t for rt in self._zones.values() for t in rt.members}
        self._admitted &= keep


_KIND_ORDER = {"exclusion": 0, "entry": 1, "presence": 2}


@dataclass
class _Link:
    track: int
    x_mm: float
    y_mm: float
    t_s: float


class TrackLinker:
    """Track ids for positions that come without them, kept through short losses.

    A position continues the nearest track seen within ``rejoin_s`` if it lies within
    ``rejoin_mm`` plus ``speed_mm_s`` times the gap of that track's last position; else it
    starts a new track (ids count up from 1). Several positions at once are matched
    greedily, closest pair first, so the linker serves a multi-target tracker too.
    """

    def __init__(self, rejoin_s: float = DEFAULT_HOLD_S, rejoin_mm: float = 500.0,
                 speed_mm_s: float = 1000.0) -> None:
        self.rejoin_s = rejoin_s
        self.rejoin_mm = rejoin_mm
        self.speed_mm_s = speed_mm_s
        self._tracks: list[_Link] = []
        self._next = 1

    @property
    def alive(self) -> tuple[int, ...]:
        return tuple(t.track for t in self._tracks)

    def link(self, t_s: float, positions: Sequence[tuple[float, float, float | None]]
             ) -> list[Observation]:
        """One observation per (x_mm, y_mm, sigma_mm) position, in the given order."""
        self._tracks = [t for t in self._tracks if t_s - t.t_s <= self.rejoin_s]
        pairs = []
        for i, (x, y, _) in enumerate(positions):
            for j, tr in enumerate(self._tracks):
                gap = max(0.0, t_s - tr.t_s)
                d = math.hypot(x - tr.x_mm, y - tr.y_mm)
                if d <= self.rejoin_mm + self.speed_mm_s * gap:
                    pairs.append((d, i, j))
        pairs.sort()
        taken_pos: dict[int, int] = {}
        taken_track: set[int] = set()
        for _, i, j in pairs:
            if i in taken_pos or j in taken_track:
                continue
            taken_pos[i] = j
            taken_track.add(j)
        out = []
        for i, (x, y, sigma) in enumerate(positions):
            if i in taken_pos:
                tr = self._tracks[taken_pos[i]]
                tr.x_mm, tr.y_mm, tr.t_s = x, y, t_s
            else:
                tr = _Link(self._next, x, y, t_s)
                self._next += 1
                self._tracks.append(tr)
            out.append(Observation(tr.track, x, y, sigma))
        return out
