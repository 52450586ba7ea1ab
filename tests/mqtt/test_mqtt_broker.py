"""The publisher against a real mosquitto, checked by an independent subscriber."""

from __future__ import annotations

import asyncio
import itertools
import time
from collections.abc import Sequence
from typing import Any

from mqtt_support import (
    Received,
    Subscriber,
    mqtt_settings,
    retained,
    running,
    wait_state,
)

from app.benchmarks.mosquitto import Mosquitto
from app.benchmarks.snapshot_feed import SnapshotMaker, feed
from app.integrations.zone_feed import ZoneState
from app.service.hub import Hub
from tracking.geometry import Rig

REQUIRED = {  # Home Assistant's required keys per MQTT platform
    "sensor": {"state_topic"},
    "binary_sensor": {"state_topic"},
    "switch": {"command_topic"},
    "button": {"command_topic"},
    "select": {"command_topic", "options"},
}
COMMON = {"unique_id", "device", "availability_topic", "name"}


class Zones:
    """A zone feed the test edits (the protocol the zone engine implements)."""

    def __init__(self, *zones: ZoneState) -> None:
        self.zones = list(zones)

    def zone_states(self) -> Sequence[ZoneState]:
        return self.zones


class NoControls:
    async def pause(self) -> None: ...

    async def resume(self) -> None: ...

    async def set_estimator(self, name: str) -> Any: ...

    async def capture_background(self) -> dict[str, Any]:
        return {}


def _configs(messages: list[Received], node: str = "rig-a") -> dict[str, Any]:
    return {m.topic: m.json() for m in messages
            if m.topic.endswith("/config") and f"/{node}/" in m.topic and m.payload}


EXPECTED_OBJECTS = {
    "sensor/rig-a/x", "sensor/rig-a/y", "sensor/rig-a/sigma", "binary_sensor/rig-a/presence",
    "binary_sensor/rig-a/zone_desk", "binary_sensor/rig-a/zone_door",
    *(f"sensor/rig-a/{s}_{what}" for s in ("left", "right")
      for what in ("state", "frame_rate", "errors")),
    "switch/rig-a/pause", "button/rig-a/capture_background", "sensor/rig-a/background",
    "select/rig-a/estimator",
}


async def test_discovery_configs_carry_what_home_assistant_requires(
        broker: Mosquitto, rig: Rig) -> None:
    zones = Zones(ZoneState("desk", "Desk", False), ZoneState("door", "Door", True))
    settings = mqtt_settings(broker.port, commands=True)
    with Subscriber(broker.port) as sub:
        async with running(settings, zones=zones, controls=NoControls()) as pub:
            await wait_state(pub, "connected")
            hub = Hub()
            hub.add_listener(pub.on_snapshot)
            await feed(hub, SnapshotMaker(rig), 1.0)
            await asyncio.to_thread(sub.wait_for, lambda ms: len(_configs(ms)) >= len(
                EXPECTED_OBJECTS), what="every discovery config")
        configs = _configs(sub.snapshot())
    assert {t.removeprefix("homeassistant/").removesuffix("/config")
            for t in configs} == EXPECTED_OBJECTS
    for topic, config in configs.items():
        component = topic.split("/")[1]
        missing = (REQUIRED[component] | COMMON) - config.keys()
        assert not missing, f"{topic} lacks {missing}"
        assert config["availability_topic"] == "tof-tracker/rig-a/availability"
        assert config["device"]["identifiers"] == ["tof_tracker_rig-a"]
        assert {"name", "model", "sw_version", "configuration_url"} <= config["device"].keys()
        assert config["unique_id"] == "tof_tracker_rig-a_" + topic.split("/")[3]
        for key in ("state_topic", "command_topic"):
            if key in config:
                assert config[key].startswith("tof-tracker/rig-a/")
    x = configs["homeassistant/sensor/rig-a/x/config"]
    assert (x["unit_of_measurement"], x["state_class"]) == ("mm", "measurement")
    presence = configs["homeassistant/binary_sensor/rig-a/presence/config"]
    assert (presence["device_class"], presence["payload_on"]) == ("occupancy", "ON")
    assert configs["homeassistant/sensor/rig-a/left_state/config"]["entity_category"] == \
        "diagnostic"
    assert configs["homeassistant/select/rig-a/estimator/config"]["options"] == ["best",
                                                                               "paper"]
    # retained: Home Assistant started later still finds every entity, and the states
    held = retained(broker.port, "#")
    assert set(configs) <= held.keys()
    assert held["tof-tracker/rig-a/availability"].text == "offline"  # the clean stop's
    assert held["tof-tracker/rig-a/zone/door"].text == "ON"
    assert held["tof-tracker/rig-a/zone/desk"].text == "OFF"
    assert held["tof-tracker/rig-a/presence"].text == "ON"
    assert set(held["tof-tracker/rig-a/position"].json()) >= {
        "t", "valid", "x_mm", "y_mm", "sigma_mm", "estimator"}


async def test_unique_ids_and_configs_are_the_same_after_a_restart(broker: Mosquitto) -> None:
    runs = []
    for _ in range(2):
        with Subscriber(broker.port, ("homeassistant/#",)) as sub:
            async with running(mqtt_settings(broker.port)) as pub:
                await wait_state(pub, "connected")
                got = await asyncio.to_thread(sub.wait_for,
                                              lambda ms: len(_configs(ms)) >= 10)
        runs.append(_configs(got))
    assert runs[0] == runs[1]


async def test_states_arrive_at_the_configured_rate(broker: Mosquitto, rig: Rig) -> None:
    with Subscriber(broker.port, ("tof-tracker/#",)) as sub:
        async with running(mqtt_settings(broker.port, position_hz=2.0)) as pub:
            await wait_state(pub, "connected")
            hub = Hub()
            hub.add_listener(pub.on_snapshot)
            sent = await feed(hub, SnapshotMaker(rig), 5.0)  # 300 mm/s: 150 mm per 0.5 s
            await asyncio.sleep(0.3)
        positions = sub.on("tof-tracker/rig-a/position")
    assert sent >= 70
    assert 8 <= len(positions) <= 11, [m.at_s for m in positions]
    stamps = [m.json()["t"] for m in positions]  # when each was decided, not delivered
    assert min(b - a for a, b in itertools.pairwise(stamps)) >= 0.5 - 1e-3
    body = positions[-1].json()
    assert body["valid"] is True and 150 < body["x_mm"] < 800 and body["sigma_mm"] == 5.0
    assert [m.text for m in sub.on("tof-tracker/rig-a/presence")] == ["ON"]


async def test_a_still_target_does_not_flood_the_recorder(broker: Mosquitto, rig: Rig) -> None:
    with Subscriber(broker.port, ("tof-tracker/+/position",)) as sub:
        async with running(mqtt_settings(broker.port)) as pub:
            await wait_state(pub, "connected")
            hub = Hub()
            hub.add_listener(pub.on_snapshot)
            await feed(hub, SnapshotMaker(rig), 4.0,
                       path=lambda t: (400.0 + 3.0 * (int(t * 15) % 3), 300.0))
            await asyncio.sleep(0.3)
        assert len(sub.on("tof-tracker/rig-a/position")) == 1  # 60 snapshots, 1 message


async def test_deleting_a_zone_removes_its_entity(broker: Mosquitto, rig: Rig) -> None:
    zones = Zones(ZoneState("desk", "Desk", True), ZoneState("door", "Door", False))
    desk_config = "homeassistant/binary_sensor/rig-a/zone_desk/config"
    with Subscriber(broker.port) as sub:
        async with running(mqtt_settings(broker.port), zones=zones) as pub:
            await wait_state(pub, "connected")
            await asyncio.to_thread(sub.wait_topic, desk_config)
            zones.zones = [ZoneState("door", "Front door", False)]  # PUT /api/zones
            pub.zones_changed()
            await asyncio.to_thread(sub.wait_topic, desk_config, b"")
            await asyncio.to_thread(sub.wait_topic, "tof-tracker/rig-a/zone/desk", b"")
            door = await asyncio.to_thread(
                sub.wait_topic, "homeassistant/binary_sensor/rig-a/zone_door/config")
            assert door.json()["name"] == "Front door"
            held = await asyncio.to_thread(retained, broker.port, "#")
    assert desk_config not in held and "tof-tracker/rig-a/zone/desk" not in held
    assert "homeassistant/binary_sensor/rig-a/zone_door/config" in held


async def test_a_zone_deleted_while_the_service_was_down_is_removed_at_start(
        broker: Mosquitto) -> None:
    desk_config = "homeassistant/binary_sensor/rig-a/zone_desk/config"
    async with running(mqtt_settings(broker.port),
                       zones=Zones(ZoneState("desk", "Desk", True))) as pub:
        await wait_state(pub, "connected")
        await asyncio.sleep(0.3)
    assert desk_config in retained(broker.port, "#")
    async with running(mqtt_settings(broker.port), zones=Zones()) as pub:
        await wait_state(pub, "connected")
        deadline = time.monotonic() + 5
        while desk_config in (held := await asyncio.to_thread(retained, broker.port, "#",
                                                               settle_s=0.2)):
            assert time.monotonic() < deadline, "stale zone config still retained"
    assert "tof-tracker/rig-a/zone/desk" not in held
    assert "homeassistant/binary_sensor/rig-a/presence/config" in held


async def test_two_rigs_on_one_broker_never_mix(broker: Mosquitto, rig: Rig) -> None:
    with Subscriber(broker.port) as sub:
        async with running(mqtt_settings(broker.port, node_id="rig-a")) as a, \
                running(mqtt_settings(broker.port, node_id="rig-b")) as b:
            await wait_state(a, "connected")
            await wait_state(b, "connected")
            hub_a, hub_b = Hub(), Hub()
            hub_a.add_listener(a.on_snapshot)
            hub_b.add_listener(b.on_snapshot)
            await asyncio.gather(
                feed(hub_a, SnapshotMaker(rig), 2.0, path=lambda t: (100.0 + 100 * t, 200.0)),
                feed(hub_b, SnapshotMaker(rig), 2.0, path=lambda t: (900.0, 700.0 + 100 * t)))
            await asyncio.sleep(0.3)
            held = await asyncio.to_thread(retained, broker.port, "#")
    messages = sub.snapshot()
    for node, other in (("rig-a", "rig-b"), ("rig-b", "rig-a")):
        mine = [m for m in messages if f"/{node}/" in m.topic]
        assert len(_configs(messages, node)) == 10
        for m in mine:
            assert other not in m.payload.decode(), m
        for cfg in _configs(messages, node).values():
            assert cfg["unique_id"].startswith(f"tof_tracker_{node}_")
            assert cfg["device"]["identifiers"] == [f"tof_tracker_{node}"]
    xs_a = [m.json()["x_mm"] for m in sub.on("tof-tracker/rig-a/position") if m.json()["valid"]]
    ys_b = [m.json()["y_mm"] for m in sub.on("tof-tracker/rig-b/position") if m.json()["valid"]]
    assert xs_a and all(100 <= x <= 300 for x in xs_a)
    assert ys_b and all(700 <= y <= 900 for y in ys_b)
    assert len(_configs(list(held.values()), "rig-a")) == 10  # neither cleaned up the other
    assert len(_configs(list(held.values()), "rig-b")) == 10
