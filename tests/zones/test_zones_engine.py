"""The occupancy state machines: hysteresis, hold, exclusion, entry gating, events, linking."""

from __future__ import annotations

import pytest

from tracking.zones import Observation, TrackLinker, Zone, ZoneEngine, ZoneEvent

SQUARE = ((0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0))


def zone(zid: str = "a", kind: str = "presence", points: tuple = SQUARE,
         margin_mm: float = 20.0, hold_s: float = 1.0) -> Zone:
    return Zone(zid, zid.upper(), kind, points, margin_mm, hold_s)  # type: ignore[arg-type]


def shifted(dx: float, dy: float = 0.0) -> tuple[tuple[float, float], ...]:
    return tuple((x + dx, y + dy) for x, y in SQUARE)


def kinds(events: list[ZoneEvent]) -> list[tuple[str, str, int | None]]:
    return [(e.zone_id, e.kind, e.track) for e in events]


def at(x: float, y: float = 50.0, sigma: float | None = None, track: int = 1) -> Observation:
    return Observation(track, x, y, sigma)


def test_entering_at_the_polygon_and_leaving_beyond_the_margin() -> None:
    engine = ZoneEngine([zone(margin_mm=20)])
    assert engine.update(0, [at(105)]) == []                     # 5 mm outside: not yet
    events = engine.update(1, [at(95)])
    assert kinds(events) == [("a", "entered", 1), ("a", "occupied", 1)]
    assert events[0].cause == "inside" and "entered" in events[0].reason
    assert engine.update(2, [at(118)]) == []                     # 18 mm out: within margin
    assert engine.states()[0].state == "occupied"
    events = engine.update(3, [at(121)])                         # 21 mm out: beyond it
    assert kinds(events) == [("a", "left", 1), ("a", "cleared", 1)]
    assert events[0].cause == "outside" and "20 mm margin" in events[0].reason
    assert engine.states()[0].state == "empty"


def test_an_uncertain_estimate_enters_only_when_most_of_its_disc_is_inside() -> None:
    engine = ZoneEngine([zone()])
    # centre 10 mm inside the edge x = 100 with sigma 80: the circular segment beyond that
    # edge (theta = 2 acos(10/80)) is 42 % of the disc, and those beyond the top and bottom
    # edges (50 mm away: theta = 2 acos(50/80)) 13 % each, so only about a third is inside
    assert engine.update(0, [at(90, sigma=80)]) == []
    assert kinds(engine.update(1, [at(90, sigma=5)]))[0] == ("a", "entered", 1)


def test_a_lost_track_is_held_for_hold_s_then_leaves() -> None:
    engine = ZoneEngine([zone(hold_s=2.0)])
    engine.update(0.0, [at(50)])
    assert engine.update(0.5, []) == []
    state = engine.states()[0]
    assert state.state == "held" and state.held == (1,) and state.tracks == ()
    assert "held for up to 2 s" in state.reason
    assert engine.update(1.9, []) == []              # 1.9 s since last seen inside: held
    events = engine.update(2.1, [])
    assert kinds(events) == [("a", "left", 1), ("a", "cleared", 1)]
    assert events[0].cause == "hold_expired" and "longer than hold_s 2 s" in events[0].reason


def test_a_held_track_seen_inside_again_makes_no_events() -> None:
    engine = ZoneEngine([zone(hold_s=2.0)])
    engine.update(0.0, [at(50)])
    engine.update(1.0, [])
    assert engine.update(1.5, [at(60)]) == []
    state = engine.states()[0]
    assert state.state == "occupied" and state.reason == "track 1 seen inside again"


def test_a_track_seen_leaving_does_not_wait_for_the_hold() -> None:
    engine = ZoneEngine([zone(hold_s=30.0)])
    engine.update(0.0, [at(50)])
    assert kinds(engine.update(0.1, [at(300)]))[-1] == ("a", "cleared", 1)


def test_zone_with_hold_zero_clears_at_the_first_frame_without_the_track() -> None:
    engine = ZoneEngine([zone(hold_s=0.0)])
    engine.update(0.0, [at(50)])
    assert kinds(engine.update(0.07, [])) == [("a", "left", 1), ("a", "cleared", 1)]


def test_exclusion_suppresses_tracks_and_is_never_occupied() -> None:
    # presence zone (0..100), exclusion zone over its right half (50..150)
    engine = ZoneEngine([zone("room"), zone("fan", "exclusion", shifted(50))])
    assert engine.update(0, [at(80)]) == []                      # in both: suppressed
    room, fan = engine.states()
    assert room.state == "empty" and fan.state == "empty" and fan.suppressed == (1,)
    assert "suppressing track 1" in fan.reason
    assert kinds(engine.update(1, [at(20)])) == [("room", "entered", 1),
                                                 ("room", "occupied", 1)]
    # into the exclusion zone: hidden, so held, then leaves when the hold runs out
    assert engine.update(1.5, [at(80)]) == []
    assert engine.states()[0].state == "held"
    assert "suppressed by exclusion zone 'fan'" in engine.states()[0].reason
    events = engine.update(3.0, [at(80)])
    assert kinds(events) == [("room", "left", 1), ("room", "cleared", 1)]
    assert "suppressed by exclusion zone 'fan'" in events[0].reason


def test_entry_zone_gates_presence_zones() -> None:
    # door (entry) at x 100..200, room (presence) at x 0..100 next to it
    engine = ZoneEngine([zone("room", margin_mm=0), zone("door", "entry", shifted(100))])
    # a track that pops up in the room is not counted, and the room says why
    assert engine.update(0, [at(50, track=7)]) == []
    room = engine.states()[0]
    assert room.state == "empty" and room.waiting == (7,)
    assert "not passed through an entry zone" in room.reason
    assert not engine.admitted(7)
    # another track walks in through the door, then into the room
    assert kinds(engine.update(1, [at(150, track=8)])) == [("door", "entered", 8),
                                                           ("door", "occupied", 8)]
    assert engine.admitted(8)
    events = engine.update(2, [at(50, track=8)])
    assert kinds(events) == [("door", "left", 8), ("door", "cleared", 8),
                             ("room", "entered", 8), ("room", "occupied", 8)]


def test_without_entry_zones_every_track_counts() -> None:
    engine = ZoneEngine([zone()])
    assert engine.admitted(42)
    assert kinds(engine.update(0, [at(50, track=42)]))[0] == ("a", "entered", 42)


def test_occupied_and_cleared_follow_the_first_and_last_member() -> None:
    engine = ZoneEngine([zone(hold_s=0)])
    assert kinds(engine.update(0, [at(20, track=1), at(80, track=2)])) == [
        ("a", "entered", 1), ("a", "entered", 2), ("a", "occupied", 2)]
    assert kinds(engine.update(1, [at(20, track=1), at(400, track=2)])) == [("a", "left", 2)]
    assert engine.states()[0].tracks == (1,)
    assert kinds(engine.update(2, [at(400, track=2)])) == [("a", "left", 1),
                                                           ("a", "cleared", 1)]


def test_replacing_zones_keeps_unchanged_ones_and_ends_the_others() -> None:
    engine = ZoneEngine([zone("keep"), zone("move"), zone("drop")])
    engine.update(0, [at(50)])
    renamed = Zone("keep", "Kept, renamed", "presence", SQUARE, 20.0, 1.0)
    events = engine.set_zones([renamed, zone("move", points=shifted(500))], 1.0)
    assert sorted(kinds(events)) == sorted([("move", "left", 1), ("move", "cleared", 1),
                                            ("drop", "left", 1), ("drop", "cleared", 1)])
    causes = {(e.zone_id, e.cause) for e in events}
    assert causes == {("move", "zone_changed"), ("drop", "zone_removed")}
    keep, move = engine.states()
    assert keep.state == "occupied" and move.state == "empty"
    assert engine.update(2, [at(50)]) == []                       # keep stays occupied
    assert engine.zones[0].name == "Kept, renamed"


def test_duplicate_zone_ids_are_refused() -> None:
    with pytest.raises(ValueError, match="zone id 'a' is used twice"):
        ZoneEngine([zone("a"), zone("a", points=shifted(300))])


def test_bad_zone_definitions_name_the_zone() -> None:
    with pytest.raises(ValueError, match=r"zone 'x': points_mm has 2 points"):
        Zone("x", "X", "presence", ((0, 0), (1, 1)))
    with pytest.raises(ValueError, match=r"zone 'x': kind 'room'"):
        Zone("x", "X", "room", SQUARE)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"zone 'x': margin_mm"):
        Zone("x", "X", "presence", SQUARE, margin_mm=-1)


def test_stop_clears_every_occupied_zone() -> None:
    engine = ZoneEngine([zone("a"), zone("b", points=shifted(500))])
    engine.update(0, [at(50)])
    events = engine.stop(5.0)
    assert kinds(events) == [("a", "left", 1), ("a", "cleared", 1)]
    assert {e.cause for e in events} == {"stopped"}
    assert all(s.state == "empty" for s in engine.states())


def test_linker_keeps_a_track_through_a_short_loss_nearby() -> None:
    linker = TrackLinker(rejoin_s=2.0, rejoin_mm=300.0, speed_mm_s=0.0)
    assert [o.track for o in linker.link(0.0, [(0.0, 0.0, 5.0)])] == [1]
    assert [o.track for o in linker.link(0.1, [(50.0, 0.0, 5.0)])] == [1]
    assert linker.link(1.0, []) == []
    assert [o.track for o in linker.link(1.5, [(250.0, 0.0, 5.0)])] == [1]   # 200 mm, 1.4 s
    assert [o.track for o in linker.link(1.6, [(900.0, 0.0, 5.0)])] == [2]   # too far
    assert [o.track for o in linker.link(5.0, [(900.0, 0.0, 5.0)])] == [3]   # too late


def test_linker_matches_two_positions_closest_first() -> None:
    linker = TrackLinker(rejoin_mm=500.0)
    first = linker.link(0.0, [(0.0, 0.0, None), (1000.0, 0.0, None)])
    assert [o.track for o in first] == [1, 2]
    swapped = linker.link(0.1, [(990.0, 0.0, None), (10.0, 0.0, None)])
    assert [o.track for o in swapped] == [2, 1]
