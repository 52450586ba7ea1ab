"""History in the running service: what it records, the endpoints' answers and 422s, and
that a full disk or a corrupt file never stops tracking."""

from __future__ import annotations

import csv
import io
import itertools
import sqlite3
import time
from pathlib import Path
from typing import Any

import pytest
from svc_helpers import wait_for
from zone_support import MIDDLE, movable_scene, zone, zone_service

from app.history import store as store_mod


def history_ready(client: Any, predicate: Any, timeout_s: float = 20.0) -> Any:
    return wait_for(client, lambda b: b["history"] is not None and predicate(b["history"]),
                    "/api/health", timeout_s)


def test_a_visit_is_recorded_as_events_positions_heatmap_and_occupancy(
        tmp_path: Path, firmware: Any) -> None:
    # one visit: the target stands at (450, 550) for 4 s in the middle zone, in the middle
    # of the 100 mm floor cell (400..500, 500..600)
    scene, target = movable_scene()
    started = time.time()
    with zone_service(tmp_path, firmware, scene=scene,
                      zones=[zone("middle", MIDDLE, hold_s=0.3)]) as client:
        # The visit starts once the empty scene is learned (a target that walks in while
        # it is being learned is a tracking test's business: tests/tracking).
        wait_for(client, lambda b: "learning_background" not in b["flags"] and b["seq"] > 25,
                 "/api/position", 20)
        target.xy = (450.0, 550.0)
        wait_for(client, lambda b: b["zones"][0]["state"] == "occupied", "/api/zones", 20)
        time.sleep(4.0)
        target.xy = None
        wait_for(client, lambda b: b["zones"][0]["reason"].startswith("cleared"),
                 "/api/zones", 20)
        history_ready(client, lambda h: h["written_events"] >= 4)
        until = time.time() + 1
        page = client.get("/api/history", params={"since": started, "until": until}).json()
        kinds = [e["event"] for e in page["events"] if e["zone"] == "middle"]
        assert kinds == ["entered", "occupied", "left", "cleared"]
        assert page["next_since"] is None
        # positions at the default 5 Hz while the target was tracked (4 s and a little
        # more before the zone turned on: 20-30 rows)
        positions = page["positions"]
        # (a loaded machine drops a few frames, hence 16)
        assert 16 <= len(positions) <= 32, len(positions)
        # on the 0.2 s grid: 5 per second on average, never two chip frames (15 Hz) in a row
        span = positions[-1]["t"] - positions[0]["t"]
        assert 4.5 <= (len(positions) - 1) / span <= 5.5
        gaps = [b["t"] - a["t"] for a, b in itertools.pairwise(positions)]
        assert min(gaps) >= 0.1
        assert all(abs(p["x_mm"] - 450) < 40 and abs(p["y_mm"] - 550) < 40 for p in positions)
        # the heatmap puts that time into the 100 mm cell around the spot
        heat = client.get("/api/history/heatmap",
                          params={"since": started, "until": until, "cell_mm": 100}).json()
        main = max(heat["cells"], key=lambda c: c["seconds"])
        assert (main["x_mm"], main["y_mm"]) == (400, 500)
        assert main["seconds"] >= 0.9 * heat["total_s"]
        assert heat["total_s"] == pytest.approx(len(positions) * 0.2)
        # occupancy: the zone was occupied for roughly the visit
        occ = client.get("/api/history/occupancy",
                         params={"since": started, "until": until}).json()
        middle = next(z for z in occ["zones"] if z["id"] == "middle")
        assert middle["name"] == "Middle"
        assert 4.0 <= middle["occupied_s"] <= 6.5
        assert sum(h["occupied_s"] for h in middle["hours"]) == pytest.approx(
            middle["occupied_s"])


def test_csv_export(tmp_path: Path, firmware: Any) -> None:
    since = time.time()
    with zone_service(tmp_path, firmware, zones=[zone("middle", MIDDLE)]) as client:
        history_ready(client, lambda h: h["written_positions"] >= 3 and h["written_events"] >= 2)
        res = client.get("/api/history/export", params={"since": since, "what": "events"})
        assert res.status_code == 200
        assert res.headers["content-type"].startswith("text/csv")
        assert "attachment" in res.headers["content-disposition"]
        rows = list(csv.DictReader(io.StringIO(res.text)))
        assert [r["event"] for r in rows[:2]] == ["entered", "occupied"]
        assert rows[0]["zone"] == "middle" and rows[0]["reason"].startswith("track")
        pos = client.get("/api/history/export", params={"since": since}).text.splitlines()
        assert pos[0] == "t,utc,track,x_mm,y_mm,sigma_mm" and len(pos) >= 4


@pytest.mark.parametrize(("path", "params", "field"), [
    ("/api/history", {"since": 200, "until": 100}, "since"),
    ("/api/history/heatmap", {"since": 200, "until": 100}, "since"),
    ("/api/history/occupancy", {"since": 200, "until": 100}, "since"),
    ("/api/history/heatmap", {"cell_mm": 5}, "cell_mm"),
    ("/api/history/heatmap", {"cell_mm": 5000}, "cell_mm"),
    ("/api/history", {"limit": 0}, "limit"),
    ("/api/history", {"until": 1.8e12}, "until"),
    ("/api/history", {"since": "yesterday"}, "since"),
    ("/api/history/occupancy", {"since": 0, "until": 400 * 86400}, "since"),
    ("/api/history/export", {"what": "frames"}, "what"),
])
def test_bad_parameters_are_422_naming_the_field(tmp_path: Path, firmware: Any, path: str,
                                                 params: dict[str, Any], field: str) -> None:
    with zone_service(tmp_path, firmware) as client:
        res = client.get(path, params=params)
        assert res.status_code == 422, res.text
        body = res.json()
        assert body["error"] == "invalid" and f"query.{field}" in body["fields"], body


def test_history_off_answers_503_and_health_says_null(tmp_path: Path, firmware: Any) -> None:
    with zone_service(tmp_path, firmware, history={"enabled": False}) as client:
        for path in ("/api/history", "/api/history/heatmap", "/api/history/occupancy",
                     "/api/history/export"):
            res = client.get(path)
            assert res.status_code == 503 and "history is off" in res.json()["detail"]
        assert client.get("/api/health").json()["history"] is None
        assert not (tmp_path / "history.sqlite3").exists()


def full_disk(path: str) -> sqlite3.Connection:
    """A connection to a database that cannot grow at all: every write fails as on a
    full disk (SQLITE_FULL)."""
    conn = store_mod.default_connect(path)
    conn.execute("PRAGMA max_page_count = 1")
    return conn


def test_a_full_disk_stops_history_but_never_tracking(tmp_path: Path, firmware: Any) -> None:
    def fill_the_disk(service: Any) -> None:
        service.history.store.connect = full_disk

    with zone_service(tmp_path, firmware, zones=[zone("middle", MIDDLE)],
                      prepare=fill_the_disk) as client:
        health = history_ready(client, lambda h: h["state"] == "stopped")
        assert "full" in health["history"]["detail"]
        # (no position until the empty scene is learned, 1.3 s after the start)
        first = wait_for(client, lambda b: b["valid"], "/api/position", 20)
        time.sleep(1.0)
        later = client.get("/api/position").json()
        assert later["seq"] >= first["seq"] + 10 and later["valid"]
        health = client.get("/api/health")
        assert health.status_code == 200 and health.json()["status"] == "ok"
        assert client.get("/api/zones").json()["zones"][0]["state"] == "occupied"
        history_ready(client, lambda h: h["dropped"] > 0)
        metrics = client.get("/metrics").text
        dropped = next(line for line in metrics.splitlines()
                       if line.startswith("tof_tracker_history_dropped_rows_total"))
        assert float(dropped.split()[-1]) > 0


def test_a_corrupt_database_is_set_aside_at_start(tmp_path: Path, firmware: Any) -> None:
    (tmp_path / "history.sqlite3").write_bytes(b"\x00garbage" * 4096)
    with zone_service(tmp_path, firmware, zones=[zone("middle", MIDDLE)]) as client:
        health = history_ready(client, lambda h: h["state"] == "ok"
                               and h["written_positions"] > 0)
        aside = Path(health["history"]["renamed_aside"])
        assert aside.parent == tmp_path and aside.name.startswith("history.sqlite3.corrupt-")
        assert aside.read_bytes().startswith(b"\x00garbage")
        assert client.get("/api/history").json()["positions"]


def test_a_replay_reads_history_but_does_not_write_it(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient
    from service_support import make_settings, replay_app, write_clock_recording

    recording = write_clock_recording(tmp_path / "clock.jsonl", seconds=3.0)
    settings = make_settings(tmp_path / "state", zones=[zone("middle", MIDDLE)])
    with TestClient(replay_app(settings, recording)) as client:
        health = wait_for(client, lambda b: b["history"] is not None, "/api/health")
        assert health["history"]["state"] == "read_only"
        assert "replay" in health["history"]["detail"]
        time.sleep(1.5)  # frames play; nothing may reach the database
        assert client.get("/api/history").status_code == 200
    assert not (tmp_path / "state" / "history.sqlite3").exists()
