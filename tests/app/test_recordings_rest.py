"""Recordings from the service: a ``recording`` job, the list, download, delete, the budget."""

from __future__ import annotations

import gzip
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from svc_helpers import both_ok, sim_app, wait_for

from drivers.recording import open_recording
from tracking.frames import ZoneFrame


def frames_in(path: Path) -> list[ZoneFrame]:
    with open_recording(path) as rec:
        return [item for item in rec if isinstance(item, ZoneFrame)]


def until_done(client: TestClient, job_id: str, timeout_s: float = 20.0) -> dict[str, Any]:
    return wait_for(client, lambda b: b["state"] in {"done", "failed", "cancelled"},
                    f"/api/jobs/{job_id}", timeout_s=timeout_s)


@pytest.fixture
def budget_client(tmp_path: Path, firmware: Any) -> Iterator[TestClient]:
    """A service whose recordings may use 20 kB: about 25 frames of two 4x4 sensors."""
    with TestClient(sim_app(tmp_path, firmware, recordings_max_mb=0.02)) as client:
        wait_for(client, both_ok)
        yield client


def test_record_list_download_delete(sim_client: TestClient, tmp_path: Path) -> None:
    started = sim_client.post("/api/recording/start", json={"name": "demo"})
    assert started.status_code == 202, started.text
    job = started.json()
    assert job["kind"] == "recording" and job["params"]["name"] == "demo.jsonl"
    assert started.headers["location"] == f"/api/jobs/{job['id']}"
    health = wait_for(sim_client, lambda b: (b["recording"] or {}).get("frames", 0) >= 6)
    assert health["recording"]["file"] == "demo.jsonl"
    assert health["recording"]["job"] == job["id"]
    stopped = sim_client.post("/api/recording/stop")
    assert stopped.status_code == 200, stopped.text
    ended = stopped.json()
    assert ended["state"] == "done" and ended["result"]["stopped_by"] == "stop requested"
    result = ended["result"]
    path = tmp_path / "recordings" / "demo.jsonl"
    frames = frames_in(path)
    assert len(frames) == result["frames"] >= 6 and result["dropped"] == 0
    assert {f.sensor_id for f in frames} == {"left", "right"}
    assert all(0.0 <= f.t_s < 60.0 for f in frames)  # seconds since the start
    with open_recording(path) as rec:
        assert rec.header.resolution == 16
        assert [s.id for s in rec.header.sensors] == ["left", "right"]
    listed = sim_client.get("/api/recordings").json()
    assert [r["name"] for r in listed["recordings"]] == ["demo.jsonl"]
    entry = listed["recordings"][0]
    assert entry["bytes"] == path.stat().st_size == result["bytes"] == listed["used_bytes"]
    assert entry["recording"] is False and listed["active_job"] is None
    download = sim_client.get(entry["url"])
    assert download.status_code == 200 and download.content == path.read_bytes()
    assert download.headers["content-type"] == "application/x-ndjson"
    assert 'filename="demo.jsonl"' in download.headers["content-disposition"]
    assert sim_client.delete(entry["url"]).status_code == 204
    assert not path.exists() and sim_client.get("/api/recordings").json()["recordings"] == []
    assert sim_client.get(entry["url"]).status_code == 404


def test_refusals_name_the_problem(sim_client: TestClient) -> None:
    bad = sim_client.post("/api/recording/start", json={"name": "../../etc/evil"})
    assert bad.status_code == 422 and "name" in bad.json()["fields"]
    assert sim_client.post("/api/recording/stop").status_code == 409  # not recording
    job = sim_client.post("/api/recording/start", json={"name": "one"}).json()
    second = sim_client.post("/api/recording/start", json={"name": "two"})
    assert second.status_code == 409 and job["id"] in second.json()["detail"]
    # the file being written can be neither downloaded nor deleted
    for method in ("get", "delete"):
        busy = sim_client.request(method, "/api/recordings/one.jsonl")
        assert busy.status_code == 409 and "stop" in busy.json()["detail"]
    assert sim_client.get("/api/recordings").json()["recordings"][0]["recording"] is True
    sim_client.post("/api/recording/stop")
    taken = sim_client.post("/api/recording/start", json={"name": "one"})
    assert taken.status_code == 409 and "exists" in taken.json()["detail"]
    assert sim_client.get("/api/recordings/nothing.jsonl").status_code == 404
    assert sim_client.delete("/api/recordings/..secret").status_code == 422


def test_a_recording_with_seconds_ends_by_itself(sim_client: TestClient,
                                                 tmp_path: Path) -> None:
    job = sim_client.post("/api/recording/start",
                          json={"name": "short.jsonl.gz", "seconds": 0.5}).json()
    done = until_done(sim_client, job["id"])
    assert done["state"] == "done" and done["result"]["stopped_by"] == "0.5 s recorded"
    path = tmp_path / "recordings" / "short.jsonl.gz"
    with gzip.open(path) as raw:
        assert raw.readline().startswith(b'{"type":"header"')
    frames = frames_in(path)
    # 0.5 s of two sensors at 15 Hz: about 15 frames, all within the half second
    assert 8 <= len(frames) == done["result"]["frames"] <= 20
    assert max(f.t_s for f in frames) <= 0.6


def test_the_storage_budget_stops_a_recording_and_refuses_the_next(
        budget_client: TestClient) -> None:
    job = budget_client.post("/api/recording/start", json={"name": "big"}).json()
    done = until_done(budget_client, job["id"])
    assert done["state"] == "done"
    assert done["result"]["stopped_by"] == "recordings_max_mb reached"
    # stopped within one batch of frames of the 20 kB (a batch is a few frames)
    assert 20_000 <= done["result"]["bytes"] < 30_000
    refused = budget_client.post("/api/recording/start", json={"name": "more"})
    assert refused.status_code == 409 and "delete some" in refused.json()["detail"]
    listed = budget_client.get("/api/recordings").json()
    assert listed["used_bytes"] >= listed["max_bytes"] == 20_000
    assert budget_client.delete("/api/recordings/big.jsonl").status_code == 204
    assert budget_client.post("/api/recording/start", json={"name": "more"}).status_code == 202


def test_a_cancelled_recording_keeps_a_readable_file(sim_client: TestClient,
                                                     tmp_path: Path) -> None:
    job = sim_client.post("/api/recording/start", json={"name": "cut"}).json()
    wait_for(sim_client, lambda b: (b["recording"] or {}).get("frames", 0) >= 4)
    cancelled = sim_client.delete(f"/api/jobs/{job['id']}").json()
    assert cancelled["state"] == "cancelled"
    assert cancelled["result"]["file"] == "cut.jsonl"
    assert cancelled["result"]["stopped_by"] == "cancelled"
    frames = frames_in(tmp_path / "recordings" / "cut.jsonl")
    assert len(frames) == cancelled["result"]["frames"] >= 4


def test_shutdown_ends_a_recording_cleanly(tmp_path: Path, firmware: Any) -> None:
    app = sim_app(tmp_path, firmware)
    with TestClient(app) as client:
        wait_for(client, both_ok)
        client.post("/api/recording/start", json={"name": "left-running"})
        wait_for(client, lambda b: (b["recording"] or {}).get("frames", 0) >= 4)
        jobs = app.state.service.jobs
    time.sleep(0.1)
    job = jobs.jobs()[0]
    assert job.state == "cancelled" and job.error.error == "shutdown"
    # every line is whole: the file reads to the end and holds what the job counted
    frames = frames_in(tmp_path / "recordings" / "left-running.jsonl")
    assert len(frames) == job.result["frames"] >= 4
