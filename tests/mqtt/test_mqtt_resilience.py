"""Broker restarts, Home Assistant restarts, no broker, a hung broker, logins and TLS."""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path

import pytest
from mqtt_support import (
    PASSWORD,
    Subscriber,
    mqtt_settings,
    retained,
    running,
    wait_flushed,
    wait_state,
)

from app.benchmarks.mosquitto import Mosquitto, TlsFiles, free_port
from app.benchmarks.snapshot_feed import SnapshotMaker, feed
from app.integrations.outbox import MAX_TOPICS
from app.service.hub import Hub
from tracking.geometry import Rig

CONFIG_X = "homeassistant/sensor/rig-a/x/config"


async def _held(port: int, **auth: object) -> dict[str, str]:
    got = await asyncio.to_thread(retained, port, "#", **auth)
    return {topic: m.text for topic, m in got.items()}


async def test_everything_comes_back_after_the_broker_restarts(broker: Mosquitto,
                                                               rig: Rig) -> None:
    async with running(mqtt_settings(broker.port)) as pub:
        await wait_state(pub, "connected")
        hub = Hub()
        hub.add_listener(pub.on_snapshot)
        await feed(hub, SnapshotMaker(rig), 0.5, path=lambda t: (400.0, 300.0))
        await asyncio.to_thread(broker.restart)  # no persistence: every retained message lost
        assert CONFIG_X not in await _held(broker.port)
        await feed(hub, SnapshotMaker(rig), 2.0, path=lambda t: (400.0, 300.0))
        await wait_flushed(pub)
        held = await _held(broker.port)
        assert held["tof-tracker/rig-a/availability"] == "online"
        assert held["tof-tracker/rig-a/presence"] == "ON"
        assert '"x_mm":400.0' in held["tof-tracker/rig-a/position"]
        assert len([t for t in held if t.endswith("/config")]) == 10
        assert pub.status.connects == 2 and pub.health()["state"] == "connected"


async def test_home_assistant_coming_online_gets_discovery_again(broker: Mosquitto) -> None:
    async with running(mqtt_settings(broker.port)) as pub:
        await wait_state(pub, "connected")
        with Subscriber(broker.port, ("homeassistant/#",)) as ha:
            await asyncio.to_thread(ha.wait_topic, CONFIG_X)  # the retained one
            ha.clear()
            await asyncio.to_thread(ha.publish, "homeassistant/status", "online")
            again = await asyncio.to_thread(ha.wait_topic, CONFIG_X)
            assert not again.retain  # sent live, because HA asked
            await asyncio.to_thread(ha.wait_for, lambda ms: len(
                [m for m in ms if m.topic.endswith("/config")]) >= 10)
            ha.clear()
            await asyncio.to_thread(ha.publish, "homeassistant/status", "offline")
            await asyncio.sleep(0.5)
            assert not [m for m in ha.snapshot() if m.topic.endswith("/config")]


async def test_a_broker_that_is_not_there_at_start_is_found_later(tmp_path: Path,
                                                                   broker: Mosquitto) -> None:
    port = free_port()
    async with running(mqtt_settings(port)) as pub:
        await wait_state(pub, "unreachable")
        assert f"cannot reach the broker at 127.0.0.1:{port}" in (pub.status.last_error or "")
        health = pub.health()
        assert health["retry_in_s"] is not None and health["connects"] == 0
        late = Mosquitto(tmp_path / "late", port=port)
        await asyncio.to_thread(late.start)
        try:
            await wait_flushed(pub)
            held = await _held(port)
            assert held["tof-tracker/rig-a/availability"] == "online" and CONFIG_X in held
        finally:
            await pub.stop()
            await asyncio.to_thread(late.stop)


async def test_a_hung_broker_never_holds_up_snapshots_nor_grows_the_outbox(
        broker: Mosquitto, rig: Rig) -> None:
    async with running(mqtt_settings(broker.port)) as pub:
        await wait_state(pub, "connected")
        hub = Hub()
        hub.add_listener(pub.on_snapshot)
        maker = SnapshotMaker(rig)
        await feed(hub, maker, 0.5)
        broker.freeze()  # connection open, nothing read or acknowledged
        try:
            loop = asyncio.get_running_loop()
            started = loop.time()
            sent = await feed(hub, maker, 7.0)
            assert loop.time() - started < 7.5 and sent >= 100  # acquisition never waited
            assert pub.status.state != "connected"
            assert "hung broker" in (pub.status.last_error or "") or \
                "did not answer" in (pub.status.last_error or "")
            assert len(pub.outbox) <= 10 < MAX_TOPICS  # one slot per topic, not per snapshot
        finally:
            broker.thaw()
        await feed(hub, maker, 0.5)
        await wait_state(pub, "connected", timeout_s=15)
        with Subscriber(broker.port, ("tof-tracker/rig-a/position",)) as sub:
            await feed(hub, maker, 1.5)
            assert sub.on("tof-tracker/rig-a/position")


async def test_the_right_password_connects(auth_broker: Mosquitto) -> None:
    settings = mqtt_settings(auth_broker.port, username="rig", password=PASSWORD)
    async with running(settings) as pub:
        await wait_flushed(pub)
        held = await _held(auth_broker.port, username="rig", password=PASSWORD)
        assert held["tof-tracker/rig-a/availability"] == "online"


async def test_a_wrong_password_is_one_clear_log_line_and_no_crash_loop(
        auth_broker: Mosquitto, caplog: pytest.LogCaptureFixture) -> None:
    settings = mqtt_settings(auth_broker.port, username="rig", password="wrong",
                             reconnect_max_s=1.0)
    with caplog.at_level(logging.INFO, logger="app.integrations.mqtt"):
        async with running(settings) as pub:
            await wait_state(pub, "auth_failed")
            await asyncio.sleep(3.5)
            health = pub.health()
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1, errors
    assert "refused the login of user 'rig'" in errors[0]
    assert "check mqtt.username and mqtt.password" in errors[0]
    assert health["state"] == "auth_failed" and health["last_error"] in errors[0]
    assert 3 <= health["attempts"] <= 6  # retried about once a second, not in a tight loop
    assert health["connects"] == 0


async def test_no_login_on_a_broker_that_needs_one_says_so(auth_broker: Mosquitto) -> None:
    async with running(mqtt_settings(auth_broker.port)) as pub:
        await wait_state(pub, "auth_failed")
        assert "set mqtt.username and mqtt.password" in (pub.status.last_error or "")


async def test_tls_with_the_ca_file_connects(tls_broker: Mosquitto, tls_files: TlsFiles) -> None:
    settings = mqtt_settings(tls_broker.port, tls=True, ca_file=tls_files.ca)
    async with running(settings) as pub:
        await wait_flushed(pub)
        held = await _held(tls_broker.port, ca_file=tls_files.ca)
        assert held["tof-tracker/rig-a/availability"] == "online" and CONFIG_X in held


async def test_tls_without_the_right_ca_is_a_clear_error(tls_broker: Mosquitto) -> None:
    async with running(mqtt_settings(tls_broker.port, tls=True)) as pub:
        await wait_state(pub, "tls_failed")
        assert "check mqtt.ca_file" in (pub.status.last_error or "")
        assert "CERTIFICATE_VERIFY_FAILED" in (pub.status.last_error or "")


async def test_plain_mqtt_to_a_tls_port_does_not_crash(tls_broker: Mosquitto) -> None:
    async with running(mqtt_settings(tls_broker.port)) as pub:
        await asyncio.sleep(1.5)
        assert pub.status.state in {"unreachable", "reconnecting"}
        assert pub.status.attempts >= 2 and pub.status.connects == 0
