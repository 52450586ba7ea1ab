"""Zones in the running service (sim rig through the emulator and driver): GET/PUT
/api/zones, persistence, WebSocket ``zone`` messages and zone states in ``frame`` messages."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest
from zone_support import (
    CORNER,
    MIDDLE,
    movable_scene,
    wait_zone,
    zone,
    zone_service,
    zone_state,
)


def test_config_zones_are_listed_with_their_live_state(tmp_path: Path, firmware: Any) -> None:
    zones = [zone("middle", MIDDLE, hold_s=0.5), zone("corner", CORNER)]
    with zone_service(tmp_path, firmware, zones=zones) as client:
        middle = wait_zone(client, "middle", "occupied")
        assert middle["occupied"] is True and middle["tracks"]
        assert middle["reason"].startswith("occupied: track") and "inside the zone" in \
            middle["reason"]
        assert middle["points_mm"] == [[float(x), float(y)] for x, y in MIDDLE]
        assert middle["margin_mm"] == 50.0 and middle["hold_s"] == 0.5
        corner = zone_state(client, "corner")
        assert corner["state"] == "empty" and corner["occupied"] is False
        body = client.get("/api/zones").json()
        assert body["source"] == "config" and body["entry_gating"] is False


def test_put_replaces_the_zones_live_saves_them_and_tells_websocket_clients(
        tmp_path: Path, firmware: Any) -> None:
    with zone_service(tmp_path, firmware, zones=[zone("corner", CORNER)]) as client, \
            client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
        put = client.put("/api/zones", json={"zones": [zone("desk", MIDDLE)]})
        assert put.status_code == 200, put.text
        assert [z["id"] for z in put.json()["zones"]] == ["desk"]
        assert put.json()["source"] == "api" and put.json()["saved_at"] > 0
        saved = json.loads((tmp_path / "zones.json").read_text())
        assert saved["format"] == "tof-tracker-zones" and saved["zones"][0]["id"] == "desk"
        seen: dict[str, Any] = {}
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and not ("zones" in seen and "desk" in seen):
            msg = ws.receive_json()
            if msg["type"] == "zones":
                seen["zones"] = msg
            elif msg["type"] == "zone" and msg["id"] == "desk" and msg["occupied"]:
                seen["desk"] = msg
            elif msg["type"] == "zone" and msg["id"] == "corner":
                seen["corner"] = msg
        assert [z["id"] for z in seen["zones"]["zones"]] == ["desk"]
        desk = seen["desk"]
        assert desk["state"] == "occupied" and desk["event"] == "occupied"
        assert desk["reason"].startswith("occupied: track") and desk["t"] > 1e9
        assert desk["kind"] == "presence" and desk["name"] == "Desk"
        # the removed zone was announced too
        assert seen["corner"].get("removed") is True and seen["corner"]["occupied"] is False
        # frame messages carry every zone's state
        frame = next(m for m in iter(ws.receive_json, None) if m["type"] == "frame")
        assert frame["zones"] == [{"id": "desk", "state": "occupied", "occupied": True,
                                   "tracks": desk["tracks"], "held": []}]


def test_put_needs_the_token_when_one_is_set(tmp_path: Path, firmware: Any) -> None:
    body = {"zones": [zone("desk", MIDDLE)]}
    with zone_service(tmp_path, firmware, auth_token="s3cret") as client:
        missing = client.put("/api/zones", json=body)
        assert missing.status_code == 401 and missing.json()["error"] == "unauthorized"
        wrong = client.put("/api/zones", json=body, headers={"Authorization": "Bearer nope"})
        assert wrong.status_code == 401
        assert client.get("/api/zones").json()["zones"] == []
        ok = client.put("/api/zones", json=body, headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 200


BAD = [
    ({"zones": [zone("sofa", [[0, 0], [100, 0]])]}, "zones.0.points_mm",
     "zones[sofa].points_mm: has 2 points; a zone needs at least 3 corners"),
    ({"zones": [zone("ok", MIDDLE), zone("bow", [[0, 0], [100, 100], [100, 0], [0, 100]])]},
     "zones.1.points_mm", "zones[bow].points_mm: edges 1 and 3 cross"),
    ({"zones": [zone("behind", [[100, -400], [400, -400], [400, -200]])]},
     "zones.0.points_mm", "zones[behind].points_mm: entirely outside what the sensors can see"),
    ({"zones": [zone("a", MIDDLE), zone("a", CORNER)]}, "zones.1.id",
     "zones[a].id: used by zones #1 and #2"),
    ({"zones": [zone("k", MIDDLE, kind="room")]}, "zones.0.kind",
     "zones[k].kind: Input should be 'presence', 'entry' or 'exclusion'"),
    ({"zones": [zone("m", MIDDLE, margin_mm=-5)]}, "zones.0.margin_mm",
     "zones[m].margin_mm: Input should be greater than or equal to 0"),
    ({"zones": [zone("bad id!", MIDDLE)]}, "zones.0.id", "zones[bad id!].id: must be 1-32"),
    ({"zones": [zone("x", MIDDLE, colour="red")]}, "zones.0.colour",
     "zones[x].colour: Extra inputs"),
    ({"zone": []}, "zone", "Extra inputs"),
]


@pytest.mark.parametrize(("body", "field", "message"), BAD)
def test_an_invalid_put_names_the_zone_and_field_and_changes_nothing(
        tmp_path: Path, firmware: Any, body: dict[str, Any], field: str, message: str) -> None:
    with zone_service(tmp_path, firmware, zones=[zone("corner", CORNER)]) as client:
        before = client.get("/api/zones").json()
        res = client.put("/api/zones", json=body)
        assert res.status_code == 422, res.text
        err = res.json()
        assert err["error"] == "invalid" and field in err["fields"]
        assert message in err["fields"][field] and message in err["detail"]
        after = client.get("/api/zones").json()
        assert [z["id"] for z in after["zones"]] == ["corner"]
        assert after["source"] == before["source"] == "config"
        assert not (tmp_path / "zones.json").exists()


def test_a_body_that_is_not_json_is_a_422(tmp_path: Path, firmware: Any) -> None:
    with zone_service(tmp_path, firmware) as client:
        res = client.put("/api/zones", content=b"{not json",
                         headers={"Content-Type": "application/json"})
        assert res.status_code == 422 and res.json()["error"] == "invalid"


def test_zones_that_cannot_be_saved_are_not_applied(tmp_path: Path, firmware: Any) -> None:
    (tmp_path / "zones.json").mkdir()  # the save's final rename cannot replace a directory
    with zone_service(tmp_path, firmware, zones=[zone("corner", CORNER)]) as client:
        res = client.put("/api/zones", json={"zones": [zone("desk", MIDDLE)]})
        assert res.status_code == 503, res.text
        assert res.json()["error"] == "unavailable"
        assert "could not save the zones" in res.json()["detail"]
        assert "running zones are unchanged" in res.json()["detail"]
        assert [z["id"] for z in client.get("/api/zones").json()["zones"]] == ["corner"]


def test_saved_zones_survive_a_restart_unless_the_config_file_changed(
        tmp_path: Path, firmware: Any) -> None:
    config = [zone("corner", CORNER)]
    with zone_service(tmp_path, firmware, zones=config) as client:
        assert client.put("/api/zones", json={"zones": [zone("desk", MIDDLE)]}).is_success
    with zone_service(tmp_path, firmware, zones=config) as client:
        body = client.get("/api/zones").json()
        assert [z["id"] for z in body["zones"]] == ["desk"] and body["source"] == "saved"
        wait_zone(client, "desk", "occupied")
    edited = [zone("corner", CORNER, hold_s=9)]
    with zone_service(tmp_path, firmware, zones=edited) as client:
        body = client.get("/api/zones").json()
        assert [z["id"] for z in body["zones"]] == ["corner"] and body["source"] == "config"
        assert body["zones"][0]["hold_s"] == 9.0


def test_a_zone_turns_occupied_when_the_target_walks_in_and_clears_when_it_leaves(
        tmp_path: Path, firmware: Any) -> None:
    scene, target = movable_scene()
    with zone_service(tmp_path, firmware, scene=scene,
                      zones=[zone("middle", MIDDLE, hold_s=0.5)]) as client, \
            client.websocket_connect("/ws") as ws:
        time.sleep(0.5)  # the empty scene first
        target.xy = (470.0, 500.0)
        changes: list[dict[str, Any]] = []
        removed_at = None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (changes and changes[-1]["event"] ==
                                                   "cleared"):
            msg = ws.receive_json()
            if msg["type"] == "zone" and msg["id"] == "middle":
                changes.append(msg)
                if msg["event"] == "occupied":
                    time.sleep(2.0)  # stand there for a while, then leave
                    target.xy = None
                    removed_at = time.time()
        events = [m["event"] for m in changes if m["event"] in ("occupied", "cleared")]
        assert events == ["occupied", "cleared"], changes
        cleared = changes[-1]
        # the tracker drops the lost target within 0.5 s and the zone holds it 0.5 s more:
        # a track that stops being seen inside is held (a change without an event) first
        assert any("held for up to 0.5 s" in m["reason"] and m["event"] is None
                   for m in changes)
        assert cleared["cause"] == "hold_expired" and "longer than hold_s 0.5 s" in \
            cleared["reason"]
        # the hold runs from the last snapshot that saw the target, which may come up to a
        # frame period (1/15 s) before the test took it away
        assert removed_at is not None and 0.5 - 1 / 15 <= cleared["t"] - removed_at <= 3.0


def test_put_config_with_zones_points_to_the_zones_endpoint(tmp_path: Path,
                                                            firmware: Any) -> None:
    with zone_service(tmp_path, firmware) as client:
        res = client.put("/api/config", json={"zones": [zone("desk", MIDDLE)]})
        assert res.status_code == 422 and "PUT /api/zones" in res.json()["detail"]
        assert client.get("/api/zones").json()["zones"] == []
