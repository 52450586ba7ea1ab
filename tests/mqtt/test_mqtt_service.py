"""The whole service with MQTT on: sim rig -> broker, commands, health, last will, dashboard."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from mqtt_support import PASSWORD, Subscriber, retained, serve_process
from service_support import make_settings

from app.benchmarks.mosquitto import Mosquitto
from app.service.acquisition import Backoff
from app.service.sources import sim_rig
from app.web.main import create_app
from drivers.firmware import load_firmware
from drivers.sim.scene import Scene

ROOT = "tof-tracker/rig-s"
TARGET_MM = (470.0, 500.0)


def _client(tmp_path: Path, port: int, **mqtt: Any) -> TestClient:
    settings = make_settings(tmp_path, mqtt={"host": "127.0.0.1", "port": port,
                                             "node_id": "rig-s", "reconnect_max_s": 0.5,
                                             **mqtt})
    # ideal physics: these tests check that what the tracking says reaches the broker, not
    # how accurate it is
    rig = sim_rig(settings, load_firmware(None, None),
                  scene=Scene.paper_rig(target_xy_mm=TARGET_MM, physics="ideal"))
    app = create_app(settings, "sim", sources=lambda: rig.sources,
                     backoff=Backoff(initial_s=0.02, max_s=0.1, fail_after=3))
    return TestClient(app)


def _poll(client: TestClient, path: str, predicate: Any, timeout_s: float = 15.0) -> Any:
    deadline = time.monotonic() + timeout_s
    body = None
    while time.monotonic() < deadline:
        body = client.get(path).json()
        if predicate(body):
            return body
        time.sleep(0.05)
    raise AssertionError(f"{path}: condition not met; last body {body}")


@pytest.fixture
def service(tmp_path: Path, broker: Mosquitto) -> Iterator[tuple[TestClient, Subscriber]]:
    with Subscriber(broker.port) as sub, _client(tmp_path, broker.port, commands=True) as c:
        yield c, sub


def test_the_sim_rig_appears_and_its_states_flow(service: tuple[TestClient, Subscriber]) -> None:
    client, sub = service
    health = _poll(client, "/api/health", lambda b: b["mqtt"]["state"] == "connected")
    assert health["mqtt"]["broker"].startswith("127.0.0.1:")
    assert health["mqtt"]["topic_root"] == ROOT
    def tracked(ms: list[Any]) -> bool:
        return any(m.topic == f"{ROOT}/position" and m.json()["valid"] for m in ms)

    sub.wait_for(tracked, 20, "a valid position")
    pos = [m.json() for m in sub.on(f"{ROOT}/position") if m.json()["valid"]][-1]
    assert abs(pos["x_mm"] - TARGET_MM[0]) < 40 and abs(pos["y_mm"] - TARGET_MM[1]) < 40
    assert pos["estimator"] == "best" and pos["sigma_mm"] is not None
    assert sub.wait_topic(f"{ROOT}/presence", b"ON")
    rate = sub.wait_for(lambda ms: any(m.topic == f"{ROOT}/sensor/left"
                                       and m.json()["frame_rate_hz"] for m in ms), 10,
                        "a measured frame rate")
    left = [m.json() for m in rate if m.topic == f"{ROOT}/sensor/left"][-1]
    assert left["state"] == "ok" and 8 <= left["frame_rate_hz"] <= 16  # 15 Hz chips
    configs = {m.topic for m in sub.snapshot() if m.topic.endswith("/config")}
    assert len(configs) == 14  # 4 position, 2x3 sensor diagnostics, 4 commands
    cfg = [m.json() for m in sub.snapshot()
           if m.topic == "homeassistant/sensor/rig-s/x/config"][-1]
    assert cfg["device"]["configuration_url"].endswith(":8000/")
    metrics = dict(line.rsplit(" ", 1) for line in client.get("/metrics").text.splitlines()
                   if line.startswith("tof_tracker_mqtt_"))
    assert metrics["tof_tracker_mqtt_connected"] == "1.0"
    assert float(metrics["tof_tracker_mqtt_published_total"]) >= 14 + 3
    assert metrics["tof_tracker_mqtt_connects_total"] == "1.0"


def test_commands_take_the_control_path_and_are_answered(
        service: tuple[TestClient, Subscriber]) -> None:
    client, sub = service
    _poll(client, "/api/health", lambda b: b["mqtt"]["state"] == "connected"
          and b["sensors"]["left"]["state"] == "ok")
    sub.publish(f"{ROOT}/command/pause", "ON")
    _poll(client, "/api/health", lambda b: b["paused"] is True)
    sub.wait_topic(f"{ROOT}/paused", b"ON")
    sub.publish(f"{ROOT}/command/pause", "OFF")
    _poll(client, "/api/health", lambda b: b["paused"] is False)
    sub.wait_topic(f"{ROOT}/paused", b"OFF")

    sub.publish(f"{ROOT}/command/estimator", "paper")
    _poll(client, "/api/config", lambda b: b["estimator"] == "paper")
    sub.wait_topic(f"{ROOT}/estimator", b"paper")
    sub.publish(f"{ROOT}/command/estimator", "magic")
    sub.wait_for(lambda ms: any(m.topic == f"{ROOT}/command_result"
                                and m.json()["payload"] == "magic" for m in ms))
    refused = [m.json() for m in sub.on(f"{ROOT}/command_result")][-1]
    assert refused["ok"] is False and "send one of best, paper" in refused["detail"]
    assert client.get("/api/config").json()["estimator"] == "paper"

    sub.publish(f"{ROOT}/command/background", "PRESS")
    done = sub.wait_topic(f"{ROOT}/background", timeout_s=20)
    states = [m.json()["state"] for m in sub.on(f"{ROOT}/background")]
    while states[-1] == "running":
        done = sub.wait_for(lambda ms: [m.json()["state"] for m in ms
                                        if m.topic == f"{ROOT}/background"][-1] != "running",
                            20, "the capture's end")[-1]
        states = [m.json()["state"] for m in sub.on(f"{ROOT}/background")]
    assert states == ["running", "done"], done
    assert "background captured for left, right" in sub.on(f"{ROOT}/background")[-1].json()[
        "detail"]


def test_a_wrong_password_shows_in_health_and_the_rig_keeps_running(
        tmp_path: Path, auth_broker: Mosquitto) -> None:
    with _client(tmp_path, auth_broker.port, username="rig", password="nope") as client:
        body = _poll(client, "/api/health", lambda b: b["mqtt"]["state"] == "auth_failed"
                     and b["sensors"]["left"]["state"] == "ok")
        assert "refused the login of user 'rig'" in body["mqtt"]["last_error"]
        assert client.get("/api/health").status_code == 200  # MQTT is not the rig's health
        assert client.get("/api/position").status_code == 200


def test_the_right_password_from_the_environment_connects(
        tmp_path: Path, auth_broker: Mosquitto) -> None:
    with Subscriber(auth_broker.port, ("tof-tracker/#",), username="rig",
                    password=PASSWORD) as sub, \
            serve_process(tmp_path, auth_broker.port, "rig-env",
                          ("TOF_TRACKER_MQTT__USERNAME", "rig"),
                          ("TOF_TRACKER_MQTT__PASSWORD", PASSWORD)) as (_, base):
        sub.wait_topic("tof-tracker/rig-env/availability", b"online", 20)
        health = httpx.get(f"{base}/api/health").json()
        assert health["mqtt"]["state"] == "connected"
        assert PASSWORD not in httpx.get(f"{base}/api/config").text


def test_the_last_will_fires_when_the_service_is_killed(tmp_path: Path,
                                                        broker: Mosquitto) -> None:
    avail = "tof-tracker/rig-kill/availability"
    with Subscriber(broker.port, ("tof-tracker/#",)) as sub, \
            serve_process(tmp_path, broker.port, "rig-kill") as (proc, _):
        sub.wait_topic(avail, b"online", 20)
        sub.wait_topic("tof-tracker/rig-kill/presence", timeout_s=20)
        os.kill(proc.pid, signal.SIGKILL)
        offline = sub.wait_topic(avail, b"offline", 10)
        assert proc.wait(5) == -signal.SIGKILL
    assert offline.at_s > sub.on(avail)[0].at_s
    assert retained(broker.port, avail)[avail].text == "offline"
    assert "Client tof-tracker-rig-kill closed its connection" in broker.log()  # the will


def test_a_clean_stop_says_offline_itself(tmp_path: Path, broker: Mosquitto) -> None:
    avail = "tof-tracker/rig-stop/availability"
    with Subscriber(broker.port, ("tof-tracker/#",)) as sub, \
            serve_process(tmp_path, broker.port, "rig-stop") as (proc, _):
        sub.wait_topic(avail, b"online", 20)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 0
        sub.wait_topic(avail, b"offline", 5)
    assert "Client tof-tracker-rig-stop disconnected" in broker.log()  # DISCONNECT, no will


@pytest.mark.browser
def test_the_dashboard_shows_the_mqtt_state(tmp_path: Path, broker: Mosquitto) -> None:
    from playwright.sync_api import sync_playwright

    with serve_process(tmp_path, broker.port, "rig-ui") as (_, base), sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium",
                                     args=["--no-sandbox", "--disable-gpu", "--no-first-run"])
        try:
            page = browser.new_page()
            page.goto(base + "/")
            page.wait_for_function("document.getElementById('mqtt').dataset.state === "
                                   "'connected'", timeout=15000)
            line = page.locator("#mqtt")
            assert line.inner_text() == "MQTT: connected"
            assert "tof-tracker/rig-ui/" in (line.get_attribute("title") or "")
            broker.stop()
            page.wait_for_function("document.getElementById('mqtt').dataset.state !== "
                                   "'connected'", timeout=20000)
            assert line.inner_text() in {"MQTT: reconnecting…", "MQTT: broker unreachable"}
        finally:
            browser.close()


def test_zones_from_the_zone_engine_appear_turn_on_and_are_removed(
        service: tuple[TestClient, Subscriber]) -> None:
    client, sub = service
    _poll(client, "/api/health", lambda b: b["mqtt"]["state"] == "connected"
          and b["sensors"]["left"]["state"] == "ok")
    config = "homeassistant/binary_sensor/rig-s/zone_{}/config"
    around_target = [[370, 400], [570, 400], [570, 600], [370, 600]]
    far_corner = [[800, 800], [900, 800], [900, 900], [800, 900]]
    put = client.put("/api/zones", json={"zones": [
        {"id": "desk", "name": "Desk", "kind": "presence", "points_mm": around_target},
        {"id": "door", "kind": "presence", "points_mm": far_corner}]})
    assert put.status_code == 200, put.text
    desk = sub.wait_topic(config.format("desk"), timeout_s=10).json()
    assert (desk["name"], desk["device_class"]) == ("Desk", "occupancy")
    assert desk["state_topic"] == f"{ROOT}/zone/desk"
    assert sub.wait_topic(config.format("door"), timeout_s=10).json()["name"] == "door"
    sub.wait_topic(f"{ROOT}/zone/desk", b"ON", 15)  # the still target stands in it
    sub.wait_topic(f"{ROOT}/zone/door", b"OFF", 5)
    assert client.put("/api/zones", json={"zones": [
        {"id": "door", "kind": "presence", "points_mm": far_corner}]}).status_code == 200
    sub.wait_topic(config.format("desk"), b"", 10)  # Home Assistant deletes the entity
    sub.wait_topic(f"{ROOT}/zone/desk", b"", 5)
    assert [m.payload for m in sub.on(config.format("door"))][-1] != b""
