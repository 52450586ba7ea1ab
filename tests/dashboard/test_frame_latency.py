"""Frame messages carry the server's own latency (newest frame read to send), so a page can
show it without comparing two machines' clocks."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import orjson
from dash_support import sim_app
from fastapi.testclient import TestClient

from app.web.ws import with_latency


def test_latency_is_appended_to_the_encoded_message() -> None:
    text = orjson.dumps({"type": "frame", "seq": 3, "server_time": 1.5}).decode()
    out = orjson.loads(with_latency(text, 0.01234))
    # 0.01234 s = 12.34 ms, one decimal: 12.3
    assert out == {"type": "frame", "seq": 3, "server_time": 1.5, "server_latency_ms": 12.3}


def test_each_frame_says_how_old_its_newest_grid_was_when_sent(tmp_path: Path,
                                                               firmware: Any) -> None:
    app, _ = sim_app(tmp_path, firmware)
    with TestClient(app) as client, client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
        seen = []
        while len(seen) < 20:
            msg = ws.receive_json()
            if msg["type"] != "frame":
                continue
            ages = [g["age_s"] for g in msg["sensors"].values() if g["age_s"] is not None]
            if not ages:
                continue
            seen.append((msg["server_latency_ms"], min(ages) * 1000.0))
    for latency_ms, newest_age_ms in seen:
        # the grid ages are taken at publication, the latency at the send that follows:
        # never less (1 ms: the ages' rounding), and on this machine well under a second
        assert newest_age_ms - 1.0 <= latency_ms < 1000.0, seen
