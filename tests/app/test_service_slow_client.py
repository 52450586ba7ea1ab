"""A client that never reads must not stall others: real uvicorn on 127.0.0.1, real TCP."""

from __future__ import annotations

import base64
import os
import socket
import time
from pathlib import Path
from typing import Any

import httpx
import orjson
from svc_helpers import FAST_BACKOFF, live_server, make_settings, static_rig
from websockets.sync.client import connect

from app.web.main import create_app


def _dropped_sends(base: str) -> float:
    for line in httpx.get(f"{base}/metrics").text.splitlines():
        if line.startswith("tof_tracker_ws_dropped_sends_total "):
            return float(line.split()[1])
    return 0.0


def test_slow_client_does_not_stall_a_fast_one(tmp_path: Path, firmware: Any) -> None:
    # 4x4 at the chip's full 60 Hz, so the stuck client's TCP window fills quickly
    settings = make_settings(tmp_path, ranging_hz=60, integration_time_ms=5)
    rig = static_rig(settings, firmware)
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)
    with live_server(app, sndbuf=8192) as base:
        port = int(base.rsplit(":", 1)[1])
        _exercise(base, port)


def _exercise(base: str, port: int) -> None:
    slow = socket.socket()
    try:
        # The slow client: a real WebSocket handshake, a tiny receive buffer, never a read.
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
        slow.connect(("127.0.0.1", port))
        key = base64.b64encode(os.urandom(16)).decode()
        slow.sendall((f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                      f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                      "Sec-WebSocket-Version: 13\r\n\r\n").encode())
        seqs: list[int] = []
        with connect(f"ws://127.0.0.1:{port}/ws") as fast:
            assert orjson.loads(fast.recv())["type"] == "hello"
            # read until the stuck client's slot has visibly overflowed (its sends block)
            deadline = time.monotonic() + 30
            checked = time.monotonic()
            dropped = 0.0
            while time.monotonic() < deadline:
                msg = orjson.loads(fast.recv(timeout=5))
                seqs.append(msg["seq"])
                if time.monotonic() - checked > 0.5:
                    checked = time.monotonic()
                    dropped = _dropped_sends(base)
                    if dropped >= 20 and len(seqs) >= 60:
                        break
        assert dropped >= 20, "the never-reading client never backed up"
        assert httpx.get(f"{base}/api/health").json()["ws_clients"] >= 1
    finally:
        slow.close()
    published = seqs[-1] - seqs[0] + 1
    # While the other client was stuck, the fast one still received (nearly) every snapshot:
    # it may miss a few to its own scheduling, never most of them.
    assert len(seqs) >= 0.9 * published, (len(seqs), published)
    assert seqs == sorted(seqs)
