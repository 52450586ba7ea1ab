"""Sensor faults through the emulator: the service stays up, health says why, no sim data."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient
from svc_helpers import FAST_BACKOFF, both_ok, make_settings, static_rig, wait_for

from app.service.acquisition import Backoff
from app.service.sources import ChipSource
from app.web.main import create_app


def test_configured_but_absent_sensors_never_show_simulated_data(tmp_path: Path,
                                                                 firmware: Any) -> None:
    # Two sensors configured on I2C buses that do not exist on this machine.
    settings = make_settings(tmp_path, sensors=[
        {"id": "left", "bus": 240, "x_mm": 0, "yaw_deg": 45},
        {"id": "right", "bus": 241, "x_mm": 940, "yaw_deg": 135}])
    app = create_app(settings, "real", firmware=firmware, backoff=FAST_BACKOFF)
    with TestClient(app) as client:
        # fail_after=3: three failed attempts and the sensor is reported failed
        wait_for(client, lambda b: all(s["state"] == "failed" and s["errors"] >= 3
                                       for s in b["sensors"].values()))
        health = client.get("/api/health")
        assert health.status_code == 503
        body = health.json()
        assert body["mode"] == "real" and body["status"] == "down"
        for s in body["sensors"].values():
            assert s["frames"] == 0
            assert "/dev/i2c-24" in s["last_error"] and "does not exist" in s["last_error"]
        position = client.get("/api/position").json()
        assert position["valid"] is False and position["x_mm"] is None
        assert position["sensors"] == {"left": "failed", "right": "failed"}
        grids = client.get("/api/frames/latest").json()["sensors"]
        assert all(g["distance_mm"] is None for g in grids.values())
        with client.websocket_connect("/ws") as ws:
            assert ws.receive_json()["mode"] == "real"


def test_one_sensor_losing_power_leaves_the_other_running(tmp_path: Path,
                                                          firmware: Any) -> None:
    settings = make_settings(tmp_path)
    rig = static_rig(settings, firmware)
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)
    with TestClient(app) as client:
        wait_for(client, lambda b: both_ok(b) and client.get("/api/position").json()["valid"])
        # the right chip loses power and stays off (count=None: until cleared)
        rig.buses["right"].faults.arm("power_loss", "right", count=None)
        down = wait_for(client, lambda b: b["sensors"]["right"]["state"] in
                        ("retrying", "failed"))
        left_frames = down["sensors"]["left"]["frames"]
        health = wait_for(client, lambda b: b["sensors"]["left"]["frames"] >= left_frames + 5)
        assert client.get("/api/health").status_code == 200  # one sensor still delivers
        assert health["status"] == "degraded"
        assert health["sensors"]["left"]["state"] == "ok"
        assert health["sensors"]["right"]["errors"] >= 1
        position = wait_for(client, lambda b: b["sensors"]["right"] != "ok",
                            "/api/position")
        assert position["degraded"] is True or position["valid"] is False
        grids = client.get("/api/frames/latest").json()["sensors"]
        assert grids["right"]["distance_mm"] is None  # stale frames are not shown as live
        # power comes back: a full re-init (firmware upload) brings the sensor back
        rig.buses["right"].faults.clear("power_loss", "right")
        back = wait_for(client, both_ok)
        assert back["sensors"]["right"]["reinits"] >= 2
        wait_for(client, lambda b: b["valid"] and not b["degraded"], "/api/position")


class HangingBus:
    """An emulated bus that, once ``hang`` is set, blocks every transfer until released:
    a wedged I2C controller, the one fault the emulator does not model."""

    def __init__(self, bus: Any) -> None:
        self._bus = bus
        self.hang = threading.Event()
        self.release = threading.Event()

    def i2c_rdwr(self, *msgs: Any) -> None:
        if self.hang.is_set():
            self.release.wait(30)
        self._bus.i2c_rdwr(*msgs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._bus, name)


def test_a_hung_bus_stalls_only_its_own_sensor(tmp_path: Path, firmware: Any) -> None:
    from drivers.vl53l7cx import VL53L7CX

    settings = make_settings(tmp_path)
    rig = static_rig(settings, firmware)
    hanging = HangingBus(rig.buses["right"])
    rig.sources["right"] = ChipSource(
        "right", lambda: VL53L7CX(hanging, 0x29, bus_label="sim-right", firmware=firmware))
    backoff = Backoff(initial_s=0.02, max_s=0.1, fail_after=3, open_timeout_s=20.0,
                      read_timeout_s=0.5)
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=backoff)
    try:
        with TestClient(app) as client:
            wait_for(client, both_ok)
            hanging.hang.set()
            down = wait_for(client, lambda b: b["sensors"]["right"]["state"] != "ok")
            assert "did not return within 0.5 s" in down["sensors"]["right"]["last_error"]
            left = down["sensors"]["left"]["frames"]
            # the loop is free: REST answers and the left sensor keeps delivering
            after = wait_for(client, lambda b: b["sensors"]["left"]["frames"] >= left + 10)
            assert after["sensors"]["left"]["state"] == "ok"
            assert client.get("/api/health").status_code == 200
            hanging.hang.clear()
            hanging.release.set()
            wait_for(client, both_ok)
    finally:
        hanging.release.set()
