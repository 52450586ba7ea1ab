"""A bounded WebSocket load generator for the end-to-end benchmark (127.0.0.1 only).

``run_load(url, readers, seconds)`` opens ``readers`` clients that read every ``frame``
message plus, optionally, one that completes the handshake and then never reads a byte
(the worst client a dashboard can have). Each reader records, per message, the latency from
the newest sensor frame and from publication to its receipt, on this machine's wall clock
(the server stamps ``server_time`` = publication wall time and each grid's ``age_s`` =
publication minus frame read). Everything stops after ``seconds``; nothing is retried.

The clients share one core with the service on a small machine, so each must cost as
little as possible per message, or the figure measures the load generator's own queue:
a reader is a bare :class:`asyncio.Protocol` that parses the server's frames (RFC 6455:
unmasked, one frame per message, pings answered) in ``data_received`` and picks the two
timestamps out of the text. A full client library with a task per reader, ``recv`` and a
JSON decode per message costs several times more and saturated a core at 200 clients.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import hashlib
import os
import re
import socket
import time
from array import array
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from urllib.parse import urlsplit

LOOPBACK_HOSTS = ("127.0.0.1", "::1", "localhost")
WS_GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"
OP_CONT, OP_TEXT, OP_BINARY, OP_CLOSE, OP_PING, OP_PONG = 0x0, 0x1, 0x2, 0x8, 0x9, 0xA
_FRAME_TAG = b'"type":"frame"'
_SERVER_TIME = b'"server_time":'
_AGE = re.compile(rb'"age_s":(null|[-+0-9.eE]+)')
_NUMBER_END = re.compile(rb"[,}\]]")


def check_loopback(url: str) -> tuple[str, int]:
    """Host and port of ``url``; refuses anything but this machine's loopback."""
    parts = urlsplit(url)
    if parts.hostname not in LOOPBACK_HOSTS or parts.port is None:
        raise ValueError(f"{url}: the load generator only talks to 127.0.0.1:<port>")
    return parts.hostname, parts.port


@dataclass
class ReaderStats:
    """What one reading client saw during the measured window."""

    messages: int = 0
    sensor_latency_s: array[float] = field(default_factory=lambda: array("d"))
    publish_latency_s: array[float] = field(default_factory=lambda: array("d"))
    closed_early: str | None = None


def frame_times(text: bytes) -> tuple[float, float | None]:
    """``server_time`` and the smallest grid ``age_s`` of a ``frame`` message (orjson's
    compact output), without decoding the rest."""
    at = text.rindex(_SERVER_TIME) + len(_SERVER_TIME)
    end = _NUMBER_END.search(text, at)
    published_s = float(text[at:end.start() if end else len(text)])
    ages = [float(v) for v in _AGE.findall(text) if v != b"null"]
    return published_s, (min(ages) if ages else None)


def client_frame(opcode: int, payload: bytes = b"") -> bytes:
    """A masked client-to-server frame (control frames only: payload under 126 bytes)."""
    mask = os.urandom(4)
    masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
    return bytes((0x80 | opcode, 0x80 | len(payload))) + mask + masked


class _Window:
    """Shared by the readers: whether the measured window is open, who is connected."""

    def __init__(self) -> None:
        self.measuring = False
        self.stopping = False
        self.connected = 0


class _Reader(asyncio.Protocol):
    """One reading client: the handshake by hand, then frames parsed as they arrive."""

    def __init__(self, host: str, port: int, stats: ReaderStats, window: _Window) -> None:
        self._request_host = f"{host}:{port}"
        self._stats = stats
        self._window = window
        self._key = base64.b64encode(os.urandom(16))
        self._buf = bytearray()
        self._fragments: list[bytes] = []
        self._open = False
        self.transport: asyncio.Transport | None = None
        self.gone = asyncio.get_running_loop().create_future()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        transport.write(b"GET /ws HTTP/1.1\r\nHost: " + self._request_host.encode()
                        + b"\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                        b"Sec-WebSocket-Key: " + self._key
                        + b"\r\nSec-WebSocket-Version: 13\r\n\r\n")

    def data_received(self, data: bytes) -> None:
        received_s = time.time()
        self._buf += data
        if not self._open and not self._handshake():
            return
        self._frames(received_s)

    def connection_lost(self, exc: Exception | None) -> None:
        if not self._window.stopping and self._stats.closed_early is None:
            self._stats.closed_early = f"connection lost: {exc or 'closed by the server'}"
        if not self.gone.done():
            self.gone.set_result(None)

    def close(self) -> None:
        """Say goodbye (close frame, code 1000) and hang up."""
        if self.transport is not None and not self.transport.is_closing():
            if self._open:
                self.transport.write(client_frame(OP_CLOSE, (1000).to_bytes(2, "big")))
            self.transport.close()

    def _handshake(self) -> bool:
        end = self._buf.find(b"\r\n\r\n")
        if end < 0:
            return False
        head, self._buf = bytes(self._buf[:end]), self._buf[end + 4:]
        accept = base64.b64encode(hashlib.sha1(self._key + WS_GUID).digest())
        lines = head.split(b"\r\n")
        headers = {k.strip().lower(): v.strip() for k, _, v in
                   (line.partition(b":") for line in lines[1:])}
        if b" 101 " not in lines[0] + b" " or headers.get(b"sec-websocket-accept") != accept:
            self._fail(f"handshake refused: {lines[0].decode(errors='replace')}")
            return False
        self._open = True
        self._window.connected += 1
        return True

    def _frames(self, received_s: float) -> None:
        buf, pos, size = self._buf, 0, len(self._buf)
        while size - pos >= 2:
            b0, b1 = buf[pos], buf[pos + 1]
            length, head = b1 & 0x7F, 2
            if length == 126:
                if size - pos < 4:
                    break
                length, head = int.from_bytes(buf[pos + 2:pos + 4], "big"), 4
            elif length == 127:
                if size - pos < 10:
                    break
                length, head = int.from_bytes(buf[pos + 2:pos + 10], "big"), 10
            if b1 & 0x80:
                self._fail("protocol error: the server masked a frame")
                return
            if size - pos < head + length:
                break
            payload = bytes(buf[pos + head:pos + head + length])
            pos += head + length
            self._frame(b0 & 0x80 != 0, b0 & 0x0F, payload, received_s)
        del buf[:pos]

    def _frame(self, fin: bool, opcode: int, payload: bytes, received_s: float) -> None:
        if opcode in (OP_TEXT, OP_BINARY, OP_CONT):
            self._fragments.append(payload)
            if fin:
                message = b"".join(self._fragments)
                self._fragments = []
                self._message(message, received_s)
        elif opcode == OP_PING and self.transport is not None:
            self.transport.write(client_frame(OP_PONG, payload))
        elif opcode == OP_CLOSE:
            code = int.from_bytes(payload[:2], "big") if len(payload) >= 2 else None
            self._fail(f"closed by the server: {code} {payload[2:].decode(errors='replace')}")

    def _message(self, text: bytes, received_s: float) -> None:
        if not self._window.measuring or _FRAME_TAG not in text:
            return
        stats = self._stats
        published_s, newest_age_s = frame_times(text)
        stats.messages += 1
        stats.publish_latency_s.append(received_s - published_s)
        if newest_age_s is not None:
            stats.sensor_latency_s.append(received_s - published_s + newest_age_s)

    def _fail(self, why: str) -> None:
        if not self._window.stopping and self._stats.closed_early is None:
            self._stats.closed_early = why
        if self.transport is not None:
            self.transport.close()


def _stalled_client(host: str, port: int) -> socket.socket:
    """A WebSocket handshake sent by hand, then silence: this socket is never read."""
    sock = socket.create_connection((host, port), timeout=5)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET /ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
                  f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                  "Sec-WebSocket-Version: 13\r\n\r\n").encode())
    return sock


@dataclass
class LoadResult:
    readers: list[ReaderStats]
    stalled: bool
    measured_s: float


async def _connect(host: str, port: int, stats: ReaderStats, window: _Window) -> _Reader | None:
    loop = asyncio.get_running_loop()
    try:
        _, reader = await asyncio.wait_for(loop.create_connection(
            lambda: _Reader(host, port, stats, window), host, port), timeout=30)
    except (OSError, TimeoutError) as exc:  # a refused client is a figure, not a crash
        stats.closed_early = f"connect failed: {type(exc).__name__}: {exc}"
        return None
    return reader


async def run_load(url: str, readers: int, seconds: float, *, warmup_s: float = 1.0,
                   stalled_client: bool = True,
                   on_window: Callable[[bool], Awaitable[None]] | None = None,
                   ) -> LoadResult:
    """``readers`` reading clients (+ a never-reading one) for ``warmup_s + seconds``.

    ``on_window(True)`` is awaited as the measured window opens and ``on_window(False)`` as
    it closes, so a caller can sample CPU or counters over exactly that window.
    """
    host, port = check_loopback(url)
    stalled = _stalled_client(host, port) if stalled_client else None
    window = _Window()
    stats = [ReaderStats() for _ in range(readers)]
    clients: list[_Reader] = []
    try:
        connected = await asyncio.gather(*(_connect(host, port, s, window) for s in stats))
        clients = [c for c in connected if c is not None]
        deadline = time.monotonic() + 30.0
        while window.connected + sum(s.closed_early is not None for s in stats) < readers \
                and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        await asyncio.sleep(warmup_s)
        if on_window is not None:
            await on_window(True)
        window.measuring = True
        started = time.monotonic()
        await asyncio.sleep(seconds)
        window.measuring = False
        measured = time.monotonic() - started
        if on_window is not None:
            await on_window(False)
    finally:
        window.stopping = True
        for client in clients:
            client.close()
        if clients:
            await asyncio.wait([c.gone for c in clients], timeout=10)
        if stalled is not None:
            with contextlib.suppress(OSError):
                stalled.close()
    return LoadResult(stats, stalled is not None, measured)
