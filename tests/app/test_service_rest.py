"""REST endpoints through the ASGI app, on the simulated rig (real driver + emulator)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient
from svc_helpers import FAST_BACKOFF, both_ok, make_settings, static_rig, wait_for

from app.service.sources import sim_rig
from app.web.main import create_app
from drivers.sim.scene import Scene

CONTRACT_KEYS = {"t", "seq", "valid", "x_mm", "y_mm", "sigma_mm", "estimator", "sensors"}


def test_position_has_the_contract_shape_and_follows_the_target(tmp_path: Path,
                                                                firmware: Any) -> None:
    # The API's contract on the physics the configured rig describes (the simulator's
    # ``ideal``): how far off `best` is on the fitted physics, whose readings run long
    # in ways the header does not say, is measured by tools/accuracy_targets.py and
    # stated in the README's Accuracy section, not hidden in this test's bound.
    settings = make_settings(tmp_path)
    rig = sim_rig(settings, firmware,
                  scene=Scene.paper_rig(target_xy_mm=(470.0, 500.0), physics="ideal"))
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)
    with TestClient(app) as client:
        wait_for(client, both_ok)
        body = wait_for(client, lambda b: b["valid"], "/api/position")
        assert set(body) >= CONTRACT_KEYS
        assert body["sensors"] == {"left": "ok", "right": "ok"}
        assert body["estimator"] == "best"
        # The still target stands at (470, 500): the first position, before the rig
        # learner has seen the scene, is off by at most twice the sigma it reports ...
        assert body["sigma_mm"] is not None and body["sigma_mm"] > 0
        error = math.hypot(body["x_mm"] - 470.0, body["y_mm"] - 500.0)
        assert error <= 2.0 * body["sigma_mm"], body
        # ... and a few seconds later within a target radius or so (50 mm).
        settled = wait_for(client, lambda b: b["valid"] and b["seq"] >= 100,
                           "/api/position", timeout_s=30.0)
        assert abs(settled["x_mm"] - 470.0) < 60.0, settled
        assert abs(settled["y_mm"] - 500.0) < 60.0, settled
        later = client.get("/api/position").json()
        assert later["seq"] >= settled["seq"]


def test_position_without_target_has_null_coordinates(tmp_path: Path, firmware: Any) -> None:
    settings = make_settings(tmp_path)
    rig = static_rig(settings, firmware, target_xy_mm=None)
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)
    with TestClient(app) as client:
        wait_for(client, both_ok)
        body = client.get("/api/position").json()
    assert body["valid"] is False
    assert body["x_mm"] is None and body["y_mm"] is None and body["sigma_mm"] is None


def test_health_is_200_while_both_sensors_deliver(sim_client: TestClient) -> None:
    response = sim_client.get("/api/health")
    assert response.status_code == 200
    body = response.json()
    assert body["mode"] == "sim"
    assert body["status"] == "ok"
    assert body["viser_port"] is None  # 3D off in these tests
    for sensor in ("left", "right"):
        h = body["sensors"][sensor]
        assert h["state"] == "ok" and h["errors"] == 0 and h["reinits"] == 1
        assert h["last_frame_age_s"] < 1.0
        # 4x4 with every output: the driver's frame size is a fixed positive figure
        assert h["bytes_per_frame"] > 0


def test_frames_latest_has_both_grids_and_every_zones_reason(sim_client: TestClient) -> None:
    wait_for(sim_client, lambda b: b["valid"], "/api/position")
    body = sim_client.get("/api/frames/latest").json()
    assert set(body["sensors"]) == {"left", "right"}
    for grid in body["sensors"].values():
        assert grid["resolution"] == 16
        assert len(grid["distance_mm"]) == len(grid["target_status"]) == 16
        assert len(grid["reasons"]) == 16
        assert set(grid["reasons"]) <= set(body["reason_codes"])
        assert grid["used"] == [k for k, r in enumerate(grid["reasons"]) if r == "used"]
    assert any(g["used"] for g in body["sensors"].values())


def test_bad_config_is_422_naming_the_field_and_nothing_changes(sim_client: TestClient) -> None:
    before = sim_client.get("/api/config").json()
    cases = {
        "ranging_hz": {"ranging_hz": 100},        # over the 60 Hz limit at 4x4
        "estimator": {"estimator": "kalman9000"},  # not paper|best
        "target_radius_mm": {"target_radius_mm": -5},
        "port": {"port": 9999},                   # needs a restart, not live
        "no_such_key": {"no_such_key": 1},
    }
    for field, patch in cases.items():
        response = sim_client.put("/api/config", json=patch)
        assert response.status_code == 422, (field, response.text)
        body = response.json()
        assert field in body["fields"], body
        assert field in body["detail"], body
    # 8x8 allows at most 15 Hz: both together are refused, the 4x4 config stays
    response = sim_client.put("/api/config", json={"resolution": 64, "ranging_hz": 30})
    assert response.status_code == 422 and "ranging_hz" in response.json()["detail"]
    assert sim_client.get("/api/config").json() == before


def test_live_config_switches_estimator_and_resolution(sim_client: TestClient) -> None:
    response = sim_client.put("/api/config", json={"estimator": "paper"})
    assert response.status_code == 200 and response.json()["estimator"] == "paper"
    wait_for(sim_client, lambda b: b["estimator"] == "paper", "/api/position")
    response = sim_client.put("/api/config", json={"resolution": 64, "ranging_hz": 10})
    assert response.status_code == 200
    grids = wait_for(sim_client, lambda b: all(
        g["distance_mm"] is not None and len(g["distance_mm"]) == 64
        for g in b["sensors"].values()), "/api/frames/latest")
    assert grids["sensors"]["left"]["resolution"] == 64
    health = wait_for(sim_client, both_ok)
    # re-configured through a full re-init of each chip: a second init
    assert all(s["reinits"] == 2 for s in health["sensors"].values())


def test_writes_need_the_bearer_token(tmp_path: Path, firmware: Any) -> None:
    settings = make_settings(tmp_path, auth_token="s3cret")
    rig = static_rig(settings, firmware)
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)
    writes = [("post", "/api/pause", None), ("post", "/api/resume", None),
              ("put", "/api/config", {"estimator": "paper"}),
              ("post", "/api/background", None), ("post", "/api/recording/stop", None)]
    with TestClient(app) as client:
        for method, path, body in writes:
            missing = client.request(method, path, json=body)
            assert missing.status_code == 401, path
            assert "Authorization: Bearer" in missing.json()["detail"]
            wrong = client.request(method, path, json=body,
                                   headers={"Authorization": "Bearer nope"})
            assert wrong.status_code == 401 and wrong.json()["error"] == "unauthorized"
        # reads stay open
        assert client.get("/api/config").json()["auth_token"] == "***"
        good = {"Authorization": "Bearer s3cret"}
        assert client.post("/api/pause", headers=good).status_code == 200
        assert client.get("/api/position").json()["paused"] is True
        assert client.post("/api/resume", headers=good).status_code == 200
        assert client.put("/api/config", json={"estimator": "paper"},
                          headers=good).status_code == 200


def test_errors_are_json_with_a_message(sim_client: TestClient) -> None:
    not_found = sim_client.get("/api/nothing")
    assert not_found.status_code == 404
    assert not_found.json() == {"error": "not_found", "detail": "no such endpoint: GET "
                                "/api/nothing"}
    wrong_method = sim_client.delete("/api/position")
    assert wrong_method.status_code == 405 and "DELETE" in wrong_method.json()["detail"]
    bad_json = sim_client.put("/api/config", content=b"{not json",
                              headers={"Content-Type": "application/json"})
    assert bad_json.status_code == 422 and bad_json.json()["error"] == "invalid"
    huge = sim_client.put("/api/config", content=b" " * (65 * 1024),
                          headers={"Content-Type": "application/json"})
    assert huge.status_code == 413
    assert huge.json()["error"] == "too_large"


def test_metrics_count_frames_per_sensor(sim_client: TestClient) -> None:
    text = sim_client.get("/metrics").text
    frames = {}
    for line in text.splitlines():
        if line.startswith("tof_tracker_frames_total{"):
            sensor = line.split('"')[1]
            frames[sensor] = float(line.rsplit(" ", 1)[1])
    assert set(frames) == {"left", "right"} and min(frames.values()) >= 2
    assert "tof_tracker_processing_seconds_bucket" in text
    assert "tof_tracker_ws_clients 0.0" in text


def test_pause_stops_frames_and_resume_restarts(sim_client: TestClient) -> None:
    assert sim_client.post("/api/pause").json() == {"ok": True, "paused": True}
    body = wait_for(sim_client, lambda b: all(s["state"] == "paused"
                                              for s in b["sensors"].values()))
    frozen = {k: s["frames"] for k, s in body["sensors"].items()}
    assert sim_client.get("/api/health").json()["paused"] is True
    assert sim_client.post("/api/resume").json()["paused"] is False
    wait_for(sim_client, lambda b: all(s["state"] == "ok" and s["frames"] > frozen[k]
                                       for k, s in b["sensors"].items()))


def test_openapi_lists_every_endpoint(sim_client: TestClient) -> None:
    paths = sim_client.get("/openapi.json").json()["paths"]
    for path in ("/api/position", "/api/health", "/api/frames/latest", "/api/config",
                 "/api/background", "/api/pause", "/api/resume", "/api/recording/start",
                 "/api/recording/stop", "/api/jobs", "/api/jobs/{job_id}", "/api/recordings",
                 "/api/recordings/{name}", "/api/replay", "/metrics"):
        assert path in paths, path
    assert "PositionOut" in str(paths["/api/position"])
    assert sim_client.get("/docs").status_code == 200
    page = sim_client.get("/")
    assert page.status_code == 200 and "tof-tracker" in page.text
    assert sim_client.get("/static/main.js").status_code == 200
