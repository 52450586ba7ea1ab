"""Zones on the simulated person walking through the frame: the tracking's positions in, the
zone states compared with where the simulator put the person (truth, never seen by zones)."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.recording import Truth
from drivers.sim.scenarios import make_scenario
from tracking.pipeline import Pipeline
from tracking.zones import PolygonSet, TrackLinker, Zone, ZoneEngine, ZoneEvent

# the frame's inside split at x = 470 (the middle of the 940 mm baseline)
LEFT = ((-30.0, -25.0), (470.0, -25.0), (470.0, 975.0), (-30.0, 975.0))
RIGHT = ((470.0, -25.0), (970.0, -25.0), (970.0, 975.0), (470.0, 975.0))
SETTLE_S = 1.0
"""After the person crosses a zone's edge the tracker needs up to 0.5 s to drop a lost track
and the zone holds 0.5 s: such moments are not scored."""
EDGE_MM = 150.0
"""Nor are moments when the person is this close to an edge (the margin is 50 mm, the
tracking's error a few tens of mm)."""


@pytest.mark.parametrize("seed", [0, 1])
def test_zones_follow_the_walking_person(seed: int) -> None:
    scenario = make_scenario("walk", seed=seed)
    pipeline = Pipeline(scenario.scene.rig)
    engine = ZoneEngine([Zone("left", "Left", "presence", LEFT, 50.0, 0.5),
                         Zone("right", "Right", "presence", RIGHT, 50.0, 0.5)])
    linker = TrackLinker(rejoin_s=1.0)
    truth_outline = PolygonSet([np.array(LEFT), np.array(RIGHT)])
    pair: dict = {}
    truth: Truth | None = None
    was_in = [False, False]
    changed_at = [-10.0, -10.0]
    entries = [0, 0]
    scored, agreed = [0, 0], [0, 0]
    events: list[ZoneEvent] = []
    for item in scenario.items():
        if isinstance(item, Truth):
            truth = item
            continue
        pair[item.sensor_id] = item
        if len(pair) < 2:
            continue
        t = item.t_s
        result = pipeline.process(pair, t)
        pair = {}
        seen = [(result.x_mm, result.y_mm, result.sigma_mm)] if result.valid else []
        events += engine.update(t, linker.link(t, seen))
        states = engine.states()
        present = truth is not None and truth.x_mm is not None
        sd = (truth_outline.signed_distance(np.array([[truth.x_mm, truth.y_mm]]))[0]
              if present else np.full(2, np.inf))
        for z in (0, 1):
            inside = bool(sd[z] < 0)
            if inside != was_in[z]:
                was_in[z], changed_at[z] = inside, t
                entries[z] += inside
            if t - changed_at[z] < SETTLE_S or abs(sd[z]) < EDGE_MM:
                continue
            scored[z] += 1
            agreed[z] += states[z].occupied == inside
    for z, zid in enumerate(("left", "right")):
        assert scored[z] > 400, "the walk must give plenty of scored moments"
        assert agreed[z] / scored[z] >= 0.97, (zid, agreed[z], scored[z])
        occupied = sum(1 for e in events if e.zone_id == zid and e.kind == "occupied")
        # one occupancy per visit, give or take brief crossings right at the edge
        assert abs(occupied - entries[z]) <= 3, (zid, occupied, entries[z])
        assert entries[z] >= 4
