"""Jobs through the real service (sim rig, real driver + emulator): background capture as a
job, 409 naming the running job, cancel, WebSocket ``job`` messages, disconnects, shutdown."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from svc_helpers import both_ok, live_server, sim_app, wait_for

TERMINAL = {"done", "failed", "cancelled"}


def follow(client: Any, location: str, timeout_s: float = 20.0) -> list[dict[str, Any]]:
    """Poll a job's Location until it ends; every body seen, in order."""
    seen = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        body = client.get(location).json()
        seen.append(body)
        if body["state"] in TERMINAL:
            return seen
        time.sleep(0.03)
    raise AssertionError(f"job never ended: {seen[-1]}")


@pytest.fixture
def slow_client(tmp_path: Path, firmware: Any) -> Iterator[TestClient]:
    """The service ranging at 2 Hz: a background capture (5 pairs) then takes 2.5 s."""
    app = sim_app(tmp_path, firmware, target_xy_mm=None, ranging_hz=2, integration_time_ms=10)
    with TestClient(app) as client:
        wait_for(client, lambda b: all(s["state"] == "ok" for s in b["sensors"].values()))
        yield client


def test_background_capture_is_a_job_that_answers_at_once_and_persists(
        sim_client: TestClient, tmp_path: Path) -> None:
    response = sim_client.post("/api/background")
    assert response.status_code == 202, response.text
    job = response.json()
    # answered before any frame was collected: the capture is not done inside the request
    assert job["state"] == "queued" and job["progress"] == 0.0 and job["kind"] == "background"
    assert response.headers["location"] == f"/api/jobs/{job['id']}"
    seen = follow(sim_client, response.headers["location"])
    done = seen[-1]
    assert done["state"] == "done", done
    assert done["result"]["sensors"] == ["left", "right"] and done["result"]["resolution"] == 16
    progress = [b["progress"] for b in seen]
    assert progress == sorted(progress) and progress[-1] == 1.0
    saved = json.loads((tmp_path / "background-16.json").read_text())
    assert saved  # the tracking's own to_dict document
    listed = sim_client.get("/api/jobs").json()
    assert listed["jobs"][0]["id"] == job["id"] and "background" in listed["kinds"]


def test_a_second_capture_gets_409_naming_the_running_job(slow_client: TestClient) -> None:
    first = slow_client.post("/api/background").json()
    second = slow_client.post("/api/background")
    assert second.status_code == 409
    body = second.json()
    assert body["error"] == "conflict" and first["id"] in body["detail"]
    assert body["job"]["id"] == first["id"] and body["job"]["state"] in {"queued", "running"}
    assert second.headers["location"] == f"/api/jobs/{first['id']}"
    follow(slow_client, f"/api/jobs/{first['id']}")


def test_delete_cancels_a_running_capture_and_saves_nothing(slow_client: TestClient,
                                                            tmp_path: Path) -> None:
    job = slow_client.post("/api/background").json()
    wait_for(slow_client, lambda b: b["progress"] > 0, f"/api/jobs/{job['id']}")
    response = slow_client.delete(f"/api/jobs/{job['id']}")
    assert response.status_code == 200, response.text
    cancelled = response.json()
    assert cancelled["state"] == "cancelled" and 0 < cancelled["progress"] < 1
    assert cancelled["error"] == {"error": "cancelled", "detail": "cancelled on request"}
    assert not (tmp_path / "background-16.json").exists()
    again = slow_client.delete(f"/api/jobs/{job['id']}")
    assert again.status_code == 409 and "already ended" in again.json()["detail"]
    # the capture that was in the way is gone: a new one is accepted
    assert slow_client.post("/api/background").status_code == 202


def test_unknown_jobs_are_404_with_a_hint(sim_client: TestClient) -> None:
    for method in ("get", "delete"):
        response = sim_client.request(method, "/api/jobs/000000000000")
        assert response.status_code == 404
        assert response.json()["error"] == "not_found"
        assert "GET /api/jobs" in response.json()["detail"]


def test_a_capture_while_paused_is_refused_at_once(sim_client: TestClient) -> None:
    sim_client.post("/api/pause")
    response = sim_client.post("/api/background")
    assert response.status_code == 409 and "resume" in response.json()["detail"]
    assert sim_client.get("/api/jobs").json()["jobs"] == []  # no job was made


def test_websocket_tells_every_change_of_a_job(slow_client: TestClient) -> None:
    with slow_client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
        job = slow_client.post("/api/background").json()
        updates = []
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            msg = ws.receive_json()
            if msg["type"] == "job" and msg["id"] == job["id"]:
                updates.append(msg)
                if msg["state"] in TERMINAL:
                    break
    states = [u["state"] for u in updates]
    assert states[0] in {"queued", "running"} and states[-1] == "done", states
    # 5 frame pairs at 2 Hz: one progress message per pair, then saving and done
    running = [u["progress"] for u in updates if u["state"] == "running"]
    assert len([p for p in running if 0 < p < 0.9]) >= 4, running
    assert running == sorted(running)
    assert updates[-1]["result"]["sensors"] == ["left", "right"]


def test_a_page_that_connects_mid_job_sees_it_at_once(slow_client: TestClient) -> None:
    job = slow_client.post("/api/background").json()
    with slow_client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
        first = ws.receive_json()
        assert first["type"] == "job" and first["id"] == job["id"]
        assert first["state"] in {"queued", "running"}
    slow_client.delete(f"/api/jobs/{job['id']}")


def test_a_job_survives_the_client_that_started_it(tmp_path: Path, firmware: Any) -> None:
    app = sim_app(tmp_path, firmware, target_xy_mm=None)
    with live_server(app) as url:
        with httpx.Client(base_url=url, timeout=10) as client:
            wait_for(client, both_ok)
        with httpx.Client(base_url=url, timeout=10) as starter:
            location = starter.post("/api/background").headers["location"]
        # the starter has hung up; a new client finds the job done
        with httpx.Client(base_url=url, timeout=10) as client:
            done = follow(client, location)[-1]
    assert done["state"] == "done" and done["result"]["saved"] is True
    assert (tmp_path / "background-16.json").is_file()


def test_the_3d_panel_capture_waits_for_the_job_and_returns_its_result(
        sim_client: TestClient) -> None:
    controller = sim_client.app.state.service.controller
    result = sim_client.portal.call(controller.capture_background)
    assert result["saved"] is True and result["sensors"] == ["left", "right"]
    assert sim_client.get("/api/jobs").json()["jobs"][0]["state"] == "done"
