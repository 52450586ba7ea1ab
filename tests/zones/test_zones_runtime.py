"""The zone runtime between the tracker and its listeners (no service needed)."""

from __future__ import annotations

import logging

import pytest

from app.zones.config import ZoneConfig
from app.zones.runtime import ZoneRuntime, ZoneUpdate, positions_from_result
from tracking.result import TrackResult

T0 = 1_800_000_000.0
SQUARE = [(0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0)]


def seen(x: float, y: float = 50.0, *flags: str) -> TrackResult:
    return TrackResult(t_s=0.0, estimator="best", valid=True, x_mm=x, y_mm=y, sigma_mm=5.0,
                       flags=flags)


def test_only_measured_positions_are_sightings() -> None:
    assert positions_from_result(seen(10, 20)) == [(10.0, 20.0, 5.0)]
    assert positions_from_result(seen(10, 20, "single_sensor")) == [(10.0, 20.0, 5.0)]
    assert positions_from_result(seen(10, 20, "coasting")) == []
    assert positions_from_result(seen(10, 20, "gated")) == []
    assert positions_from_result(TrackResult.no_target(0.0, "best")) == []


def runtime_with(*zones: ZoneConfig) -> tuple[ZoneRuntime, list[ZoneUpdate]]:
    runtime = ZoneRuntime(list(zones))
    updates: list[ZoneUpdate] = []
    runtime.listeners.append(updates.append)
    return runtime, updates


def test_listeners_hear_events_changed_zones_and_visible_positions() -> None:
    desk = ZoneConfig(id="desk", kind="presence", points_mm=SQUARE, hold_s=0.0)
    fan = ZoneConfig(id="fan", kind="exclusion", points_mm=[(200, 0), (300, 0), (300, 100)])
    runtime, updates = runtime_with(desk, fan)
    runtime.evaluate(seen(50), T0)
    (first,) = updates
    assert [e.kind for e in first.events] == ["entered", "occupied"]
    assert [s.zone_id for s in first.changed] == ["desk"]
    assert [(o.x_mm, o.track) for o in first.visible] == [(50.0, 1)]
    runtime.evaluate(seen(55), T0 + 0.1)  # nothing changed, a position to store
    assert updates[-1].events == () and updates[-1].changed == ()
    runtime.evaluate(seen(280, 10), T0 + 0.2)  # into the exclusion zone: hidden
    last = updates[-1]
    assert [e.kind for e in last.events] == ["left", "cleared"]
    assert {s.zone_id for s in last.changed} == {"desk", "fan"}
    assert last.visible == ()  # history does not store a suppressed position


def test_paused_changes_nothing() -> None:
    desk = ZoneConfig(id="desk", kind="presence", points_mm=SQUARE, hold_s=0.0)
    runtime, updates = runtime_with(desk)
    runtime.evaluate(seen(50), T0)
    states = runtime.evaluate(TrackResult.no_target(0.0, "best"), T0 + 5, paused=True)
    assert states[0].state == "occupied" and len(updates) == 1


def test_replacing_zones_reports_removed_ones(caplog: pytest.LogCaptureFixture) -> None:
    desk = ZoneConfig(id="desk", kind="presence", points_mm=SQUARE)
    runtime, updates = runtime_with(desk)
    runtime.listeners.insert(0, lambda update: 1 / 0)  # a broken listener is only logged
    with caplog.at_level(logging.ERROR):
        runtime.evaluate(seen(50), T0)
        runtime.replace([], T0 + 1)
    assert "zone listener" in caplog.text
    last = updates[-1]
    assert last.removed == ("desk",) and [e.cause for e in last.events] == ["zone_removed"] * 2
    assert runtime.source == "api" and runtime.states == ()
