"""Security limits as a user sees them: token on writes, body size, a loud LAN warning."""

from __future__ import annotations

import contextlib
import hmac
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from rel_support import ObservedService, free_port, observed_service

import app.web.auth

TOKEN = "s3cret-token"

WRITES: list[tuple[str, str, Any]] = [
    ("PUT", "/api/config", {"estimator": "paper"}),
    ("POST", "/api/pause", None),
    ("POST", "/api/resume", None),
    ("POST", "/api/background", None),
    ("POST", "/api/recording/start", {"name": "x.jsonl"}),
    ("POST", "/api/recording/stop", None),
]
READS = ["/api/position", "/api/health", "/api/frames/latest", "/api/config", "/metrics",
         "/openapi.json"]


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory,
            firmware: Any) -> Iterator[ObservedService]:
    """One service for the refusal tests: each checks that nothing changed."""
    with observed_service(tmp_path_factory.mktemp("guarded"), firmware,
                          auth_token=TOKEN) as running:
        running.wait_healthy()
        yield running


@pytest.fixture
def writable(tmp_path: Path, firmware: Any) -> Iterator[ObservedService]:
    """A service of its own for the test that really changes things."""
    with observed_service(tmp_path, firmware, auth_token=TOKEN) as running:
        running.wait_healthy()
        yield running


@pytest.mark.parametrize(("method", "path", "body"), WRITES, ids=[w[1] for w in WRITES])
@pytest.mark.parametrize("auth", [None, "Bearer wrong-token", f"Basic {TOKEN}",
                                  f"Bearer {TOKEN}x", "Bearer "])
def test_writes_without_the_token_are_refused(guarded: ObservedService, method: str,
                                              path: str, body: Any, auth: str | None) -> None:
    headers = {} if auth is None else {"authorization": auth}
    before = guarded.client.get("/api/config").json()
    response = guarded.client.request(method, path, json=body, headers=headers)
    assert response.status_code == 401
    assert response.headers["www-authenticate"] == "Bearer"
    assert "Bearer" in response.json()["detail"] or "wrong" in response.json()["detail"]
    # nothing happened: config, pause state and recording untouched
    assert guarded.client.get("/api/config").json() == before
    health = guarded.health()
    assert health["paused"] is False and health["recording"] is None


def test_the_right_token_is_accepted(writable: ObservedService) -> None:
    auth = {"authorization": f"Bearer {TOKEN}"}
    response = writable.client.put("/api/config", json={"estimator": "paper"}, headers=auth)
    assert response.status_code == 200 and response.json()["estimator"] == "paper"
    assert response.json()["auth_token"] == "***"  # never echoed back
    assert writable.client.post("/api/pause", headers=auth).status_code == 200
    assert writable.health()["paused"] is True
    assert writable.client.post("/api/resume", headers=auth).status_code == 200


@pytest.mark.parametrize("path", READS)
def test_reads_need_no_token(guarded: ObservedService, path: str) -> None:
    assert guarded.client.get(path).status_code == 200


def test_token_compare_is_constant_time(guarded: ObservedService,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """The check goes through ``hmac.compare_digest`` (time independent of where the
    strings differ), with the token the client sent and the configured one."""
    calls: list[tuple[bytes, bytes]] = []
    real = hmac.compare_digest

    def spy(a: bytes, b: bytes) -> bool:
        calls.append((a, b))
        return real(a, b)

    monkeypatch.setattr(app.web.auth.hmac, "compare_digest", spy)
    response = guarded.client.post("/api/pause", headers={"authorization": "Bearer guess"})
    assert response.status_code == 401
    assert calls == [(b"guess", TOKEN.encode())]


def test_oversized_body_is_refused_and_changes_nothing(guarded: ObservedService) -> None:
    before = guarded.client.get("/api/config").json()
    big = b'{"estimator": "paper", "pad": "' + b"x" * (70 * 1024) + b'"}'  # > 64 KiB
    auth = {"authorization": f"Bearer {TOKEN}", "content-type": "application/json"}
    response = guarded.client.put("/api/config", content=big, headers=auth)
    assert response.status_code == 413
    assert response.json()["error"] == "too_large"
    # the same without a Content-Length (chunked): counted while reading, same answer
    chunks = iter([big[:40_000], big[40_000:]])
    response = guarded.client.put("/api/config", content=chunks, headers=auth)
    assert response.status_code == 413
    assert guarded.client.get("/api/config").json() == before


# --- the real server process ---------------------------------------------------------------

def _clean_env(tmp_path: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("TOF_TRACKER_")}
    env["TOF_TRACKER_DATA_DIR"] = str(tmp_path / "state")
    return env


@contextlib.contextmanager
def _serve(tmp_path: Path, *args: str) -> Iterator[tuple[subprocess.Popen[str], int]]:
    """``tof-tracker serve --sim --no-3d`` on a free port; stopped (and reaped) after."""
    port = free_port()
    log = (tmp_path / "serve.log").open("w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "serve", "--sim", "--no-3d", "--port", str(port),
         *args], cwd=tmp_path, env=_clean_env(tmp_path), stdout=log,
        stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and proc.poll() is None:
            with contextlib.suppress(httpx.HTTPError):
                # 200 once a sensor delivers (503 while the emulated chips boot)
                if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).is_success:
                    break
            time.sleep(0.1)
        yield proc, port
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def test_serve_warns_when_listening_beyond_localhost_without_a_token(tmp_path: Path) -> None:
    with _serve(tmp_path, "--host", "0.0.0.0") as (proc, port):
        assert proc.poll() is None, (tmp_path / "serve.log").read_text()
        # the service answers (we talk to it on 127.0.0.1 only)
        assert httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=5).status_code == 200
    log = (tmp_path / "serve.log").read_text()
    warning = [line for line in log.splitlines() if "without an auth_token" in line]
    assert warning, log
    assert "WARNING" in warning[0] and "0.0.0.0" in warning[0]
    assert "TOF_TRACKER_AUTH_TOKEN" in warning[0]  # says what to do


def test_serve_on_localhost_does_not_warn_and_caps_websocket_frames(tmp_path: Path) -> None:
    """uvicorn's own frame cap (64 KiB) guards before the app's 4 KiB check can run."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    with _serve(tmp_path, "--host", "127.0.0.1") as (proc, port):
        assert proc.poll() is None, (tmp_path / "serve.log").read_text()
        with connect(f"ws://127.0.0.1:{port}/ws", open_timeout=10) as ws:
            assert '"hello"' in str(ws.recv(timeout=10))
            ws.send("x" * (100 * 1024))
            with pytest.raises(ConnectionClosed) as info:
                for _ in range(1000):
                    ws.recv(timeout=10)
            assert info.value.rcvd is not None and info.value.rcvd.code == 1009
        assert httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=5).status_code == 200
    assert "without an auth_token" not in (tmp_path / "serve.log").read_text()
