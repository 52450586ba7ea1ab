"""``WS /ws`` through the ASGI app: hello, frames, origin, client cap, bad messages, rate."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect
from svc_helpers import FAST_BACKOFF, both_ok, make_settings, static_rig, wait_for

from app.web.main import create_app


def test_hello_then_frames_with_both_grids(sim_client: TestClient) -> None:
    with sim_client.websocket_connect("/ws") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello"
        assert hello["mode"] == "sim"
        assert [s["id"] for s in hello["rig"]["sensors"]] == ["left", "right"]
        assert hello["rig"]["resolution"] == 16 and hello["rig"]["grid"] == 4
        assert hello["rig"]["target_radius_mm"] == 50.0
        # zone 0 is the sensor's rightmost column: azimuth -22.5 deg at 4x4 (15 deg zones)
        assert hello["rig"]["zone_azimuth_deg"][0] == -22.5
        seqs = []
        for _ in range(4):
            msg = ws.receive_json()
            assert msg["type"] == "frame"
            assert set(msg["sensors"]) == {"left", "right"}
            assert len(msg["sensors"]["left"]["distance_mm"]) == 16
            assert len(msg["sensors"]["right"]["reasons"]) == 16
            assert {"x_mm", "y_mm", "sigma_mm", "valid"} <= set(msg["position"])
            assert msg["health"]["left"]["state"] == "ok"
            seqs.append(msg["seq"])
        assert seqs == sorted(seqs) and len(set(seqs)) == 4


def _close_code(client: TestClient, headers: dict[str, str] | None = None,
                send: list[Any] | None = None) -> int:
    """Connect, optionally send messages, and return the close code the server used."""
    with pytest.raises(WebSocketDisconnect) as info, \
            client.websocket_connect("/ws", headers=headers or {}) as ws:
        ws.receive_json()  # hello
        for item in send or []:
            if isinstance(item, bytes):
                ws.send_bytes(item)
            else:
                ws.send_text(item)
        while True:
            ws.receive_json()
    return info.value.code


def test_foreign_origin_is_refused_with_1008(sim_client: TestClient) -> None:
    with pytest.raises(WebSocketDisconnect) as info, sim_client.websocket_connect(
            "/ws", headers={"Origin": "http://evil.example"}):
        pass
    assert info.value.code == 1008
    # our own origin (the page we serve) is fine
    with sim_client.websocket_connect("/ws", headers={"Origin": "http://testserver"}) as ws:
        assert ws.receive_json()["type"] == "hello"


def test_configured_origin_is_allowed(tmp_path: Path, firmware: Any) -> None:
    settings = make_settings(tmp_path, allowed_origins=["http://dash.local:3000"])
    rig = static_rig(settings, firmware)
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)
    with TestClient(app) as client, client.websocket_connect(
            "/ws", headers={"Origin": "http://dash.local:3000"}) as ws:
        assert ws.receive_json()["type"] == "hello"


def test_client_cap_closes_the_extra_client_with_1013(tmp_path: Path, firmware: Any) -> None:
    settings = make_settings(tmp_path, max_ws_clients=2)
    rig = static_rig(settings, firmware)
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)
    with TestClient(app) as client:
        wait_for(client, both_ok)
        with client.websocket_connect("/ws") as a, client.websocket_connect("/ws") as b:
            assert a.receive_json()["type"] == b.receive_json()["type"] == "hello"
            with pytest.raises(WebSocketDisconnect) as info, \
                    client.websocket_connect("/ws") as c:
                c.receive_json()
            assert info.value.code == 1013
            assert client.get("/api/health").json()["ws_clients"] == 2
        # both left: a new client gets in again
        wait_for(client, lambda b: b["ws_clients"] == 0)
        with client.websocket_connect("/ws") as d:
            assert d.receive_json()["type"] == "hello"


def test_bad_messages_close_with_a_clear_code(sim_client: TestClient) -> None:
    assert _close_code(sim_client, send=["this is not json"]) == 1003
    assert _close_code(sim_client, send=['{"type": "launch"}']) == 1003
    assert _close_code(sim_client, send=['{"type": "subscribe", "max_hz": "fast"}']) == 1003
    assert _close_code(sim_client, send=["x" * 5000]) == 1009  # over the 4096-byte limit
    # a burst of 20 is allowed; the 21st valid message inside a second is a flood
    flood = ['{"type": "subscribe", "max_hz": 5}'] * 40
    assert _close_code(sim_client, send=flood) == 1008


def test_subscribe_lowers_the_rate(sim_client: TestClient) -> None:
    with sim_client.websocket_connect("/ws") as ws:
        ws.receive_json()
        ws.send_json({"type": "subscribe", "max_hz": 2})
        ws.receive_json()  # possibly sent before the request arrived
        start = time.monotonic()
        received = 0
        while time.monotonic() - start < 1.6:
            ws.receive_json()
            received += 1
    # 2 Hz for 1.6 s: at most 1 + ceil(1.6 * 2) = 5 messages; the chips run at 15 Hz,
    # so an unthrottled client would get about 24.
    assert 1 <= received <= 5, received
