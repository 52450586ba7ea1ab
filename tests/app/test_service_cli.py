"""``tof-tracker serve``: mode choice, refusals with one-line reasons, and replay."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from svc_helpers import wait_for

from app.cli import main
from app.commands.serve import _replay_setup, choose_mode, security_warnings
from app.config import load_settings
from app.web.main import create_app
from drivers.recording import RecordingHeader, RecordingWriter
from drivers.sim.scene import Scene
from tracking.geometry import Rig


def _args(**values: object) -> argparse.Namespace:
    base: dict[str, object] = {"replay": None, "sim": False, "speed": 1.0, "loop": False}
    base.update(values)
    return argparse.Namespace(**base)


def test_no_sensors_configured_and_none_answering_runs_sim_loudly(
        caplog: pytest.LogCaptureFixture) -> None:
    loaded = load_settings({}, use_env=False, search_default_files=False)
    assert not loaded.sensors_configured
    # this machine has no /dev/i2c-0 or /dev/i2c-1, so nothing can answer
    assert not Path("/dev/i2c-1").exists() and not Path("/dev/i2c-0").exists()
    with caplog.at_level(logging.WARNING):
        assert choose_mode(_args(), loaded) == "sim"
    assert any(r.levelno == logging.WARNING and "SIMULATED" in r.getMessage()
               for r in caplog.records)


def test_configured_sensors_are_never_replaced_by_the_simulator() -> None:
    loaded = load_settings({"sensors": [{"id": "left", "bus": 1}]}, use_env=False,
                           search_default_files=False)
    assert loaded.sensors_configured
    assert choose_mode(_args(), loaded) == "real"
    assert choose_mode(_args(sim=True), loaded) == "sim"  # only when asked for


def test_listening_beyond_localhost_without_token_warns() -> None:
    open_lan = load_settings({"host": "0.0.0.0"}, use_env=False,
                             search_default_files=False).settings
    assert any("auth_token" in w for w in security_warnings(open_lan))
    with_token = load_settings({"host": "0.0.0.0", "auth_token": "t"}, use_env=False,
                               search_default_files=False).settings
    assert security_warnings(with_token) == []
    local = load_settings({}, use_env=False, search_default_files=False).settings
    assert security_warnings(local) == []


def test_missing_firmware_fails_with_the_how_to(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["serve", "--sim", "--firmware", str(tmp_path / "nope"),
                 "--data-dir", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("tof-tracker: error: ")
    assert "nope" in err[0] and "does not exist" in err[0]


def test_bad_replay_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"type": "frame"}\n')
    assert main(["serve", "--replay", str(tmp_path / "missing.jsonl")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["serve", "--replay", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.jsonl" in err[0]


def _write_recording(path: Path, hz: int = 15) -> None:
    """1 s of the empty frame, then 1 s with a still target at (400, 450)."""
    # A rig unlike the default one (baseline 800 mm, 8x8) shows the header wins.
    rig = Rig.paper(baseline_mm=800.0, resolution=64)
    empty = Scene.paper_rig(target_xy_mm=None, baseline_mm=800.0, physics="ideal")
    target = Scene.paper_rig(target_xy_mm=(400.0, 450.0), baseline_mm=800.0, physics="ideal")
    header = RecordingHeader(resolution=64, ranging_hz=hz, sensors=rig.sensors,
                             target_radius_mm=50.0)
    with RecordingWriter(path, header) as writer:
        for n in range(2 * hz):
            scene = empty if n < hz else target
            for sid in ("left", "right"):
                writer.frame(scene.measure(sid, 64, n / hz, seq=n))


def test_replay_takes_the_rig_from_the_header_and_loops(tmp_path: Path) -> None:
    path = tmp_path / "demo.jsonl"
    _write_recording(path)
    loaded = load_settings({"data_dir": str(tmp_path), "enable_3d": False}, use_env=False,
                           search_default_files=False)
    settings, rig, sources = _replay_setup(_args(replay=path, speed=2.0, loop=True), loaded)
    assert settings.resolution == 64 and rig.baseline_mm == 800.0
    app = create_app(settings, "replay", sources=sources, rig=rig)
    with TestClient(app) as client:
        position = wait_for(client, lambda b: b["valid"], "/api/position")
        # first lap: 1 s empty, then the still target at (400, 450); the tracking puts
        # it within about a target radius (50 mm)
        assert abs(position["x_mm"] - 400.0) < 60 and abs(position["y_mm"] - 450.0) < 60
        # 2 s of recording at 2x plays in 1 s: three laps' worth of frames means it loops
        health = wait_for(client, lambda b: all(s["frames"] >= 90
                                                for s in b["sensors"].values()))
        assert health["mode"] == "replay"
        with client.websocket_connect("/ws") as ws:
            hello = ws.receive_json()
        assert hello["mode"] == "replay" and hello["rig"]["resolution"] == 64
        assert hello["rig"]["sensors"][1]["x_mm"] == 800.0
        refused = client.put("/api/config", json={"resolution": 16})
        assert refused.status_code == 422 and "recording" in refused.json()["detail"]
        assert client.put("/api/config", json={"estimator": "paper"}).status_code == 200


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_serve_stops_cleanly_on_a_signal(tmp_path: Path, sig: signal.Signals) -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    env = {k: v for k, v in os.environ.items() if not k.startswith("TOF_TRACKER_")}
    proc = subprocess.Popen([sys.executable, "-m", "app", "serve", "--sim", "--no-3d",
                             "--port", str(port), "--data-dir", str(tmp_path)],
                            env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"http://127.0.0.1:{port}/api/health").status_code == 200:
                    break
            time.sleep(0.1)
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "Application shutdown complete" in out
    with socket.socket() as again:  # the port is free for the next start
        again.bind(("127.0.0.1", port))
