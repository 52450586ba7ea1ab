"""Properties of the zone state machines over random zones and random tracks (hypothesis)."""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tracking.zones import Observation, Zone, ZoneEngine, ZoneEvent


def star_polygon(cx: float, cy: float, radii: list[float]) -> tuple[tuple[float, float], ...]:
    """Corners at evenly spread angles around (cx, cy): always a simple polygon, and every
    segment from the centre to a corner lies inside it (star-shaped about the centre)."""
    n = len(radii)
    return tuple((cx + r * math.cos(2 * math.pi * k / n), cy + r * math.sin(2 * math.pi * k / n))
                 for k, r in enumerate(radii))


polygons = st.builds(star_polygon, st.floats(0, 1000), st.floats(0, 1000),
                     st.lists(st.floats(60, 400), min_size=3, max_size=9))


@settings(max_examples=150, deadline=None)
@given(cx=st.floats(0, 1000), cy=st.floats(0, 1000),
       radii=st.lists(st.floats(60, 400), min_size=3, max_size=9), margin=st.floats(20, 150),
       sigma_share=st.floats(0, 0.9), seed=st.integers(0, 2**32 - 1))
def test_noise_within_the_margin_never_makes_a_zone_flap(
        cx: float, cy: float, radii: list[float], margin: float, sigma_share: float,
        seed: int) -> None:
    # A track that stands inside the zone and jitters by at most (margin - sigma) around
    # that spot keeps its whole 1-sigma disc within the polygon grown by the margin, so
    # after it enters it never leaves: one `entered` and one `occupied`, nothing else.
    points = star_polygon(cx, cy, radii)
    rng = np.random.default_rng(seed)
    sigma = sigma_share * margin * 0.5
    jitter = margin - sigma
    k = int(rng.integers(len(points)))
    u = float(rng.uniform(0.6, 0.999))  # toward a corner: near the outline, still inside
    spot = (cx + u * (points[k][0] - cx), cy + u * (points[k][1] - cy))
    engine = ZoneEngine([Zone("z", "z", "presence", points, margin_mm=margin, hold_s=1.0)])
    first = engine.update(0.0, [Observation(1, spot[0], spot[1], 0.0)])
    assert [e.kind for e in first] == ["entered", "occupied"]
    events: list[ZoneEvent] = []
    for step in range(1, 200):
        angle = rng.uniform(0, 2 * math.pi)
        r = jitter * math.sqrt(rng.uniform(0, 1))
        x, y = spot[0] + r * math.cos(angle), spot[1] + r * math.sin(angle)
        events += engine.update(step / 15.0, [Observation(1, x, y, sigma)])
    assert events == []
    assert engine.states()[0].state == "occupied"


def test_without_the_margin_the_same_jitter_flaps() -> None:
    # the counterpart of the property: a track on the edge of a zone with no margin goes
    # in and out with every few frames of 5 mm noise
    rng = np.random.default_rng(0)
    square = ((0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0))
    flappy = ZoneEngine([Zone("z", "z", "presence", square, margin_mm=0.0, hold_s=0.0)])
    steady = ZoneEngine([Zone("z", "z", "presence", square, margin_mm=20.0, hold_s=0.0)])
    counts = {"flappy": 0, "steady": 0}
    for step in range(100):
        obs = [Observation(1, 100.0 + float(rng.normal(0, 5)), 50.0, 0.0)]
        counts["flappy"] += sum(e.kind == "left" for e in flappy.update(step, obs))
        counts["steady"] += sum(e.kind == "left" for e in steady.update(step, obs))
    assert counts["flappy"] > 10 and counts["steady"] == 0


observation_steps = st.lists(
    st.tuples(st.floats(0.0, 0.5),  # time step, s
              st.lists(st.tuples(st.integers(1, 3), st.floats(-200, 1200), st.floats(-200, 1200),
                                 st.one_of(st.none(), st.floats(0, 150))),
                       max_size=3)),
    min_size=1, max_size=60)
zone_specs = st.lists(st.tuples(polygons, st.sampled_from(["presence", "entry", "exclusion"]),
                                st.floats(0, 100), st.floats(0, 2)), min_size=1, max_size=4)


def run(specs: list, steps: list, replace_at: int | None = None
        ) -> tuple[ZoneEngine, list[ZoneEvent], list[tuple[str, ...]]]:
    zones = [Zone(f"z{i}", f"z{i}", kind, pts, margin, hold)
             for i, (pts, kind, margin, hold) in enumerate(specs)]
    engine = ZoneEngine(zones)
    events: list[ZoneEvent] = []
    states: list[tuple[str, ...]] = []
    t = 0.0
    for n, (dt, raw) in enumerate(steps):
        t += dt
        if n == replace_at:  # redraw the first zone, drop the last
            moved = zones[0].points_mm[::-1] if len(zones) else ()
            new = [Zone(zones[0].id, "moved", zones[0].kind, tuple(moved)), *zones[1:-1]]
            events += engine.set_zones(new, t)
        seen: dict[int, Observation] = {}
        for track, x, y, sigma in raw:
            seen[track] = Observation(track, x, y, sigma)
        events += engine.update(t, list(seen.values()))
        states.append(tuple(s.state for s in engine.states()))
    events += engine.stop(t + 1.0)
    return engine, events, states


@settings(max_examples=200, deadline=None)
@given(specs=zone_specs, steps=observation_steps, replace=st.one_of(st.none(),
                                                                    st.integers(0, 59)))
def test_events_strictly_alternate_and_match_the_state(specs: list, steps: list,
                                                        replace: int | None) -> None:
    _, events, _ = run(specs, steps, replace)
    membership: dict[tuple[str, int | None], str] = defaultdict(lambda: "left")
    zone_state: dict[str, str] = defaultdict(lambda: "cleared")
    open_members: dict[str, int] = defaultdict(int)
    last_t = -math.inf
    for e in events:
        assert e.t_s >= last_t
        last_t = e.t_s
        if e.kind in ("entered", "left"):
            key = (e.zone_id, e.track)
            assert membership[key] != e.kind, f"{e.kind} twice in a row for {key}"
            membership[key] = e.kind
            open_members[e.zone_id] += 1 if e.kind == "entered" else -1
            assert open_members[e.zone_id] >= 0
        else:
            assert zone_state[e.zone_id] != e.kind, f"{e.kind} twice in a row for {e.zone_id}"
            zone_state[e.zone_id] = e.kind
            # occupied exactly when the first member came, cleared when the last one went
            assert (open_members[e.zone_id] > 0) == (e.kind == "occupied")
        assert e.reason and e.cause
    # stop() closed everything
    assert all(v == "left" for v in membership.values())
    assert all(v == "cleared" for v in zone_state.values())


@settings(max_examples=200, deadline=None)
@given(specs=zone_specs, steps=observation_steps)
def test_exclusion_zones_never_produce_occupancy(specs: list, steps: list) -> None:
    # every exclusion zone also appears as a presence zone on exactly the same ground:
    # whatever is in the presence copy is in the exclusion zone first, so is suppressed
    doubled = []
    for pts, kind, margin, hold in specs:
        doubled.append((pts, kind, margin, hold))
        if kind == "exclusion":
            doubled.append((pts, "presence", margin, hold))
    _engine, events, states = run(doubled, steps)
    kinds = [k for _, k, _, _ in doubled]
    shadowed = {f"z{i}" for i, k in enumerate(kinds)
                if k == "exclusion" or (i > 0 and kinds[i - 1] == "exclusion"
                                        and k == "presence")}
    assert not [e for e in events if e.zone_id in shadowed]
    for row in states:
        for i, state in enumerate(row):
            if f"z{i}" in shadowed:
                assert state == "empty"
