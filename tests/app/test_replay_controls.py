"""Replay controls: the timeline's seek and speed, and ``GET``/``PUT /api/replay`` on a
service replaying a recording whose zone 0 reads the recording time (1000 mm + 100 mm/s),
so what the service plays can be read back from ``/api/frames/latest``."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from service_support import replay_app, write_clock_recording
from svc_helpers import FAST_BACKOFF, make_settings, wait_for

from app.service.sources import ReplayTimeline
from tracking.frames import ZoneFrame

HZ = 10
SECONDS = 6.0


def recording_time(frame: ZoneFrame) -> float:
    return round((float(frame.distance_mm[0]) - 1000.0) / 100.0, 3)


def recording_time_shown(client: TestClient) -> float:
    """The recording time of the frame the service shows now (from zone 0 of ``left``)."""
    grid = client.get("/api/frames/latest").json()["sensors"]["left"]
    return (grid["distance_mm"][0] - 1000.0) / 100.0


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


# -- the timeline -----------------------------------------------------------------------------

def test_seek_plays_from_the_new_place_and_wakes_a_waiting_reader(tmp_path: Path) -> None:
    clock = FakeClock()
    timeline = ReplayTimeline(write_clock_recording(tmp_path / "r.jsonl"), monotonic=clock)
    frames = timeline.frames("left")
    assert recording_time(next(frames)) == 0.0  # due at once: the clock has not moved
    got: list[float] = []
    # the reader now waits for the frame at 0.1 s, which never comes due on this clock
    reader = threading.Thread(target=lambda: got.append(recording_time(next(frames))),
                              daemon=True)
    reader.start()
    time.sleep(0.05)
    assert not got  # still waiting
    timeline.seek(3.0)
    reader.join(timeout=5)
    assert got == [pytest.approx(3.0)]  # woke up and played the frame at 3.0 s at once
    assert timeline.position_s == pytest.approx(3.0)
    with pytest.raises(ValueError, match=r"within 0-6\.000"):
        timeline.seek(7.0)


def test_speed_changes_the_pace_from_here_without_a_jump(tmp_path: Path) -> None:
    clock = FakeClock()
    timeline = ReplayTimeline(write_clock_recording(tmp_path / "r.jsonl"), monotonic=clock)
    # at 1x, recording second 2.0 plays 2 s after the start (t = 0)
    assert timeline.start_s + timeline._offset_s(2.0, 0) == pytest.approx(2.0)
    clock.t = 1.0  # one second played, at 1x: recording time 1.0 is playing now
    timeline.set_speed(4.0)
    # from here at 4x: recording second 2.0 is 1 s of recording away, 0.25 s of wall time
    assert timeline.start_s + timeline._offset_s(2.0, 0) == pytest.approx(1.25)
    assert timeline.start_s + timeline._offset_s(1.0, 0) == pytest.approx(1.0)  # no jump
    with pytest.raises(ValueError, match="must be > 0"):
        timeline.set_speed(0)


# -- the service ----------------------------------------------------------------------------

@pytest.fixture
def replay_client(tmp_path: Path) -> Iterator[TestClient]:
    path = write_clock_recording(tmp_path / "clock.jsonl")
    settings = make_settings(tmp_path, ranging_hz=HZ, integration_time_ms=10)
    app = replay_app(settings, path, backoff=FAST_BACKOFF)
    with TestClient(app) as client:
        wait_for(client, lambda b: all(s["state"] == "ok" for s in b["sensors"].values()))
        yield client


def test_replay_state_says_where_it_is(replay_client: TestClient) -> None:
    state = replay_client.get("/api/replay").json()
    assert state["file"] == "clock.jsonl" and state["speed"] == 1.0
    assert state["duration_s"] == pytest.approx(6.0)  # 60 frames at 10 Hz: 5.9 s + a period
    assert (state["paused"], state["loop"], state["ended"]) == (False, False, False)
    later = wait_for(replay_client, lambda b: b["position_s"] > state["position_s"] + 0.2,
                     "/api/replay")
    assert later["position_s"] <= state["duration_s"]


def test_seek_pause_and_speed_through_the_api(replay_client: TestClient) -> None:
    sought = replay_client.put("/api/replay", json={"position_s": 4.0, "paused": True})
    assert sought.status_code == 200, sought.text
    assert sought.json()["paused"] is True
    # paused at the new place: a reader that was mid-read may still take one more frame
    # (0.1 s at 10 Hz), then the position stands still
    time.sleep(0.3)
    held = replay_client.get("/api/replay").json()["position_s"]
    assert 4.0 <= held <= 4.1 + 1e-9
    time.sleep(0.3)
    assert replay_client.get("/api/replay").json()["position_s"] == held
    resumed = replay_client.put("/api/replay", json={"paused": False}).json()
    assert resumed["paused"] is False
    wait_for(replay_client, lambda b: 4.0 <= recording_time_shown(replay_client) < 5.5,
             "/api/replay")
    replay_client.put("/api/replay", json={"position_s": 0.0, "speed": 10.0})
    wait_for(replay_client, lambda b: recording_time_shown(replay_client) < 1.0)
    start_s, start_rec = time.monotonic(), replay_client.get("/api/replay").json()
    later = wait_for(replay_client, lambda b: b["position_s"] >= 4.0, "/api/replay")
    wall_s = time.monotonic() - start_s
    # 10x: four recording seconds in well under the four a 1x replay would take
    assert later["speed"] == 10.0 and wall_s < 3.0, (start_rec, later, wall_s)


def test_a_seek_after_the_end_plays_on(replay_client: TestClient) -> None:
    replay_client.put("/api/replay", json={"position_s": 5.5, "speed": 5.0})
    ended = wait_for(replay_client, lambda b: b["ended"], "/api/replay")
    assert ended["position_s"] == pytest.approx(5.9)  # the last frame
    wait_for(replay_client, lambda b: all(s["state"] == "failed"
                                          for s in b["sensors"].values()))
    replay_client.put("/api/replay", json={"position_s": 1.0, "speed": 1.0})
    wait_for(replay_client, lambda b: all(s["state"] == "ok" for s in b["sensors"].values()))
    state = replay_client.get("/api/replay").json()
    assert state["ended"] is False and 1.0 <= state["position_s"] < 3.0
    wait_for(replay_client, lambda b: 1.0 <= recording_time_shown(replay_client) < 3.0)


def test_bad_replay_values_are_422_and_change_nothing(replay_client: TestClient) -> None:
    before = replay_client.get("/api/replay").json()
    for patch, field in (({"speed": 100}, "speed"), ({"position_s": 60}, "position_s"),
                         ({"speed": 0}, "speed"), ({"rewind": True}, "rewind")):
        response = replay_client.put("/api/replay", json=patch)
        assert response.status_code == 422, patch
        assert field in response.json()["fields"], response.json()
    assert replay_client.get("/api/replay").json()["speed"] == before["speed"]


def test_replay_controls_refuse_a_live_service(sim_client: TestClient) -> None:
    for response in (sim_client.get("/api/replay"),
                     sim_client.put("/api/replay", json={"speed": 2})):
        assert response.status_code == 409
        assert "serve --replay" in response.json()["detail"]

