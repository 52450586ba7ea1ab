"""Zones on the simulated person walking through the frame: the tracking's positions in, the
zone states compared with where the simulator put the person (scoring only: zones never see
it)."""

from __future__ import annotations

import numpy as np
import pytest

from app.zones.runtime import positions_from_result
from drivers.sim.scenarios import make_scenario
from tracking.frames import ZoneFrame
from tracking.pipeline import Pipeline
from tracking.zones import PolygonSet, TrackLinker, Zone, ZoneEngine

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
    person = scenario.scene.targets[0].trajectory  # where the simulator puts them (scoring)
    pipeline = Pipeline(scenario.scene.rig)
    engine = ZoneEngine([Zone("left", "Left", "presence", LEFT, 50.0, 0.5),
                         Zone("right", "Right", "presence", RIGHT, 50.0, 0.5)])
    linker = TrackLinker(rejoin_s=1.0)
    truth_outline = PolygonSet([np.array(LEFT), np.array(RIGHT)])
    pair: dict[str, ZoneFrame] = {}
    was_in = [False, False]
    changed_at = [-10.0, -10.0]
    scored, agreed, visits = [0, 0], [0, 0], [0, 0]
    spurious: list[tuple[str, float, float]] = []
    for item in scenario.items():
        if not isinstance(item, ZoneFrame):
            continue
        pair[item.sensor_id] = item
        if len(pair) < 2:
            continue
        t = item.t_s
        result = pipeline.process(pair, t)
        pair = {}
        events = engine.update(t, linker.link(t, positions_from_result(result)))
        states = engine.states()
        where = person.at(t)
        sd = (truth_outline.signed_distance(np.array([[where[1], where[2]]]))[0]
              if where is not None else np.full(2, np.inf))
        for e in events:  # a zone must never turn on while the person is well away from it
            z = 0 if e.zone_id == "left" else 1
            if e.kind == "occupied" and sd[z] > EDGE_MM:
                spurious.append((e.zone_id, t, float(sd[z])))
        for z in (0, 1):
            inside = bool(sd[z] < 0)
            if inside != was_in[z]:
                was_in[z], changed_at[z] = inside, t
                visits[z] += inside
            if t - changed_at[z] < SETTLE_S or abs(sd[z]) < EDGE_MM:
                continue
            scored[z] += 1
            agreed[z] += states[z].occupied == inside
    assert spurious == []
    for z, zid in enumerate(("left", "right")):
        assert visits[z] >= 5 and scored[z] > 400, "the walk must visit both halves often"
        # a few moments are lost to the tracking's own errors (a leg seen as the person)
        assert agreed[z] / scored[z] >= 0.95, (zid, agreed[z], scored[z])
