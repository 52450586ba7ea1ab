"""``WS /ws``: a ``hello``, then ``frame`` messages at up to the chip rate (each with the
server's own latency figure, ``server_latency_ms``), ``job`` messages
whenever a job changes (app/jobs) and ``zone`` messages whenever a zone does (app/zones).

Each client has a one-item slot in the hub (newest wins), its own sender task and its own
receiver task, so a client that never reads only loses frames: it cannot grow memory or
delay anyone else. Close codes: 1008 origin refused / too many messages, 1013 server full,
1003 a message that is not a valid command, 1009 a message over the size limit.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Awaitable, Callable
from typing import Any

import orjson
from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app.config import Settings
from app.web import serialize

log = logging.getLogger(__name__)
router = APIRouter()

CLOSE_POLICY = 1008
CLOSE_UNSUPPORTED = 1003
CLOSE_TOO_BIG = 1009
CLOSE_TRY_AGAIN = 1013
MAX_MESSAGE_BYTES = 4096
"""Client messages are tiny commands; anything bigger is refused."""
MESSAGE_RATE_HZ = 10.0
MESSAGE_BURST = 20
ADMISSION_RATE_HZ = 100.0
ADMISSION_BURST = 10
"""New WebSocket clients admitted per second (see :class:`RateLimit`)."""


def origin_allowed(websocket: WebSocket, settings: Settings) -> bool:
    """No Origin (a non-browser client), our own origin, or one the config allows."""
    origin = websocket.headers.get("origin")
    if origin is None:
        return True
    origin = origin.rstrip("/").lower()
    allowed = {o.rstrip("/").lower() for o in settings.allowed_origins}
    if "*" in allowed or origin in allowed:
        return True
    host = websocket.headers.get("host", "").lower()
    scheme = "https" if websocket.url.scheme == "wss" else "http"
    return bool(host) and origin == f"{scheme}://{host}"


class RateLimit:
    """``rate_hz`` events per second on average, bursts of up to ``burst`` at once.

    Each event is given a slot ``1 / rate_hz`` after the previous one, but never earlier
    than a burst's worth before now (a token bucket, kept as the next free slot). A client's
    messages use :meth:`take`, which refuses an event that has no slot yet; admissions use
    :meth:`wait`, which books the next slot and sleeps until it: two hundred dashboards
    reconnecting at once (a restart, a network blip) would otherwise make the event loop do
    nothing but handshakes, and the sensors' reading threads, which need the same GIL,
    would miss chip frames. A paced client only waits a little longer for its ``101``.
    """

    def __init__(self, rate_hz: float, burst: int, *,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], Awaitable[None]] = asyncio.sleep) -> None:
        self.interval_s = 1.0 / rate_hz
        self.burst_s = (burst - 1) * self.interval_s
        self.next_s = -math.inf
        self._clock = clock
        self._sleep = sleep

    def _slot(self, now: float) -> float:
        return max(self.next_s, now - self.burst_s)

    def take(self) -> bool:
        """Count an event now; False (and nothing counted) when it is over the limit."""
        now = self._clock()
        slot = self._slot(now)
        if slot - now > 1e-9:  # 1e-9: not just rounding of the burst arithmetic
            return False
        self.next_s = slot + self.interval_s
        return True

    async def wait(self) -> None:
        """Book the next slot and return when it comes (at once while within the burst)."""
        now = self._clock()
        slot = self._slot(now)
        self.next_s = slot + self.interval_s
        if slot - now > 1e-9:
            await self._sleep(slot - now)


class _Client:
    def __init__(self) -> None:
        self.max_hz: float | None = None
        self.changed = asyncio.Event()


async def _close(websocket: WebSocket, code: int, reason: str) -> None:
    with contextlib.suppress(Exception):
        await websocket.close(code=code, reason=reason)


@router.websocket("/ws")
async def ws_endpoint(websocket: WebSocket) -> None:
    svc = websocket.app.state.service
    settings: Settings = svc.settings
    if not origin_allowed(websocket, settings):
        svc.metrics.ws_rejected.labels("origin").inc()
        log.warning("websocket refused: origin %s not allowed",
                    websocket.headers.get("origin"))
        await websocket.close(code=CLOSE_POLICY, reason="origin not allowed")
        return
    await svc.ws_admission.wait()
    await websocket.accept()
    if svc.ws_clients >= settings.max_ws_clients:
        svc.metrics.ws_rejected.labels("full").inc()
        await _close(websocket, CLOSE_TRY_AGAIN,
                     f"server full: {settings.max_ws_clients} clients; try again later")
        return
    svc.ws_clients += 1
    svc.metrics.ws_clients.set(svc.ws_clients)
    sub = svc.hub.subscribe(events=True)
    client = _Client()
    try:
        await websocket.send_text(serialize.dumps(svc.hello()).decode())
        for text in svc.active_job_messages():  # a page opened mid-job shows it at once
            await websocket.send_text(text)
        sender = asyncio.create_task(_send_loop(websocket, svc, sub, client))
        try:
            code, reason = await _receive_loop(websocket, client)
        finally:
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await sender
        if code is not None:
            await _close(websocket, code, reason)
    except WebSocketDisconnect:
        pass
    finally:
        svc.hub.unsubscribe(sub)
        svc.ws_clients -= 1
        svc.metrics.ws_clients.set(svc.ws_clients)


async def _send_loop(websocket: WebSocket, svc: Any, sub: Any, client: _Client) -> None:
    """Send the newest snapshot whenever there is one, no faster than the client asked.

    This runs once per client per frame (12 000 times a second at 200 clients and 60 Hz),
    so it only does what is specific to the client: the message is encoded once per
    snapshot (``svc.messages``) and sent through the ASGI ``send`` directly.
    """
    last_sent_s = 0.0
    send, messages, observe = websocket.send, svc.messages, svc.metrics.latency.observe
    monotonic = time.monotonic
    while True:
        await sub.wait()
        for event in sub.take_events():  # job and zone changes: rare, never rate-limited
            await send({"type": "websocket.send", "text": event})
        snap = sub.poll()
        if snap is None:
            continue
        if client.max_hz:
            wait_s = last_sent_s + 1.0 / client.max_hz - monotonic()
            if wait_s > 0:
                await asyncio.sleep(wait_s)
                snap = sub.poll() or snap
        text, newest_s = messages.frame(snap)
        now_s = monotonic()
        if newest_s is not None:
            latency_s = max(0.0, now_s - newest_s)
            text = with_latency(text, latency_s)
            observe(latency_s)
        await send({"type": "websocket.send", "text": text})
        last_sent_s = monotonic()


def with_latency(text: str, latency_s: float) -> str:
    """The encoded ``frame`` message with ``server_latency_ms`` added: the server's own
    measure, on its monotonic clock, from the read of the newest sensor frame in it to
    this client's send. A page shows it as the server's latency; unlike
    ``Date.now() - server_time`` it does not depend on the two machines' clocks agreeing.

    The message is encoded once per snapshot for every client; this appends one field to
    that text (a copy, no re-encoding)."""
    return f'{text[:-1]},"server_latency_ms":{latency_s * 1000.0:.1f}}}'


async def _receive_loop(websocket: WebSocket, client: _Client) -> tuple[int | None, str]:
    """Handle client commands; returns the close code to use (None: the client left)."""
    bucket = RateLimit(MESSAGE_RATE_HZ, MESSAGE_BURST)
    while True:
        message = await websocket.receive()
        if message["type"] == "websocket.disconnect":
            return None, ""
        text, data = message.get("text"), message.get("bytes")
        raw = text.encode() if text is not None else (data or b"")
        if len(raw) > MAX_MESSAGE_BYTES:
            return CLOSE_TOO_BIG, f"message over {MAX_MESSAGE_BYTES} bytes"
        if not bucket.take():
            return CLOSE_POLICY, f"too many messages (over {MESSAGE_RATE_HZ:g}/s)"
        try:
            command = orjson.loads(raw)
        except orjson.JSONDecodeError:
            return CLOSE_UNSUPPORTED, "not JSON: send {\"type\": \"subscribe\", \"max_hz\": 5}"
        problem = _apply(command, client)
        if problem:
            return CLOSE_UNSUPPORTED, problem


def _apply(command: Any, client: _Client) -> str | None:
    """Apply one command; a message saying what is wrong, or None."""
    if not isinstance(command, dict) or command.get("type") != "subscribe":
        return "unknown message: the only command is {\"type\": \"subscribe\", \"max_hz\": N}"
    max_hz = command.get("max_hz")
    if max_hz is None:
        client.max_hz = None
        return None
    if (isinstance(max_hz, bool) or not isinstance(max_hz, int | float)
            or not math.isfinite(max_hz) or not 0 < max_hz <= 100):
        return "max_hz must be a number in (0, 100]"
    client.max_hz = float(max_hz)
    return None
