"""WebSocket clients that misbehave: refused with the documented close code, nobody else hurt.

Close codes (``app/web/ws.py``): 1003 a message that is not a valid command, 1009 a message
over 4096 bytes, 1008 too many messages (over 10/s after a burst of 20) or a foreign
Origin, 1013 server full. After each abuse a well-behaved client that was connected all
along must still receive consecutive snapshots and ``/api/health`` must still answer.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from rel_support import ObservedService, observed_service
from starlette.testclient import WebSocketTestSession
from starlette.websockets import WebSocketDisconnect

MAX_MESSAGE_BYTES = 4096
BURST = 20


@pytest.fixture(scope="module")
def obs(tmp_path_factory: pytest.TempPathFactory,
        firmware: Any) -> Iterator[ObservedService]:
    """One service for the module: every test leaves it with no client connected."""
    with observed_service(tmp_path_factory.mktemp("ws"), firmware,
                          max_ws_clients=4) as running:
        running.wait_healthy()
        yield running


def _frames(ws: WebSocketTestSession, n: int) -> list[int]:
    """The seq of the next ``n`` frame messages."""
    seqs: list[int] = []
    while len(seqs) < n:
        msg = ws.receive_json()
        if msg["type"] == "frame":
            seqs.append(msg["seq"])
    return seqs


def _close_code(ws: WebSocketTestSession) -> int:
    """Read until the server closes; the close code it sent."""
    with pytest.raises(WebSocketDisconnect) as info:
        for _ in range(10_000):
            ws.receive_text()
    return info.value.code


ABUSE: list[tuple[str, Any, int]] = [
    ("not json", "{this is not json", 1003),
    ("binary garbage", b"\x00\xff\xfe\x80" * 16, 1003),
    ("unknown command", '{"type": "shutdown"}', 1003),
    ("json array", "[1, 2, 3]", 1003),
    ("bad max_hz", '{"type": "subscribe", "max_hz": "fast"}', 1003),
    ("nan max_hz", '{"type": "subscribe", "max_hz": NaN}', 1003),
    ("negative max_hz", '{"type": "subscribe", "max_hz": -5}', 1003),
    ("oversize", '{"type": "subscribe", "pad": "' + "x" * MAX_MESSAGE_BYTES + '"}', 1009),
]


@pytest.mark.parametrize(("message", "code"), [(m, c) for _, m, c in ABUSE],
                         ids=[name for name, _, _ in ABUSE])
def test_bad_message_closes_only_that_client(obs: ObservedService, message: Any,
                                             code: int) -> None:
    with obs.client.websocket_connect("/ws") as good:
        assert good.receive_json()["type"] == "hello"
        _frames(good, 1)
        with obs.client.websocket_connect("/ws") as bad:
            assert bad.receive_json()["type"] == "hello"
            if isinstance(message, bytes):
                bad.send_bytes(message)
            else:
                bad.send_text(message)
            assert _close_code(bad) == code
        # the well-behaved client keeps getting new snapshots, in order
        seqs = _frames(good, 3)
        assert seqs == sorted(seqs) and len(set(seqs)) == 3
        assert obs.client.get("/api/health").status_code == 200
    obs.wait(lambda: obs.health()["ws_clients"] == 0, "both clients counted out")


def test_message_flood_is_cut_off(obs: ObservedService) -> None:
    with obs.client.websocket_connect("/ws") as good, \
            obs.client.websocket_connect("/ws") as flood:
        assert good.receive_json()["type"] == "hello"
        assert flood.receive_json()["type"] == "hello"
        # a valid command 3x the burst, sent faster than the 10/s refill can matter:
        # the bucket holds 20, so the 21st message (within ms of the first) is refused
        for _ in range(3 * BURST):
            flood.send_text('{"type": "subscribe", "max_hz": 5}')
        assert _close_code(flood) == 1008
        seqs = _frames(good, 3)
        assert len(set(seqs)) == 3


def test_a_valid_subscribe_is_accepted(obs: ObservedService) -> None:
    """The abuse limits do not hit a normal client: a few commands, frames keep coming."""
    with obs.client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
        for hz in (5, 30, 15):
            ws.send_text(f'{{"type": "subscribe", "max_hz": {hz}}}')
        seqs = _frames(ws, 3)
        assert len(set(seqs)) == 3


@pytest.mark.parametrize("origin", ["http://evil.example", "null",
                                    "http://testserver.evil.example"])
def test_foreign_origin_is_refused(obs: ObservedService, origin: str) -> None:
    with pytest.raises(WebSocketDisconnect) as info, obs.client.websocket_connect(
            "/ws", headers={"origin": origin}) as ws:
        ws.receive_json()
    assert info.value.code == 1008
    metrics = obs.client.get("/metrics").text
    assert 'tof_tracker_ws_rejected_total{reason="origin"}' in metrics


def test_own_origin_and_no_origin_are_accepted(obs: ObservedService) -> None:
    # TestClient's Host is "testserver": a page served by us has Origin http://testserver
    for headers in ({"origin": "http://testserver"}, {}):
        with obs.client.websocket_connect("/ws", headers=headers) as ws:
            assert ws.receive_json()["type"] == "hello"


def test_client_cap_refuses_the_extra_client(obs: ObservedService) -> None:
    # max_ws_clients = 4: four are served, the fifth gets 1013 "try again later"
    sessions = [obs.client.websocket_connect("/ws") for _ in range(4)]
    opened = [s.__enter__() for s in sessions]
    try:
        for ws in opened:
            assert ws.receive_json()["type"] == "hello"
        assert obs.health()["ws_clients"] == 4
        with obs.client.websocket_connect("/ws") as extra:
            assert _close_code(extra) == 1013
        # the four keep receiving
        for ws in opened:
            _frames(ws, 1)
    finally:
        for s in sessions:
            s.__exit__(None, None, None)
    obs.wait(lambda: obs.health()["ws_clients"] == 0, "all clients counted out")
    # a slot freed is a slot usable again
    with obs.client.websocket_connect("/ws") as again:
        assert again.receive_json()["type"] == "hello"
