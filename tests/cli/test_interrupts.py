"""Ctrl-C ends every command quietly; the simulator's child ignores the current directory."""

from __future__ import annotations

from pathlib import Path

import httpx
import numpy as np
import psutil
import pytest
from cli_support import ctrl_c, free_port, started, wait_until

from drivers.recording import open_recording
from drivers.sim.process import SceneProcess
from drivers.sim.scene import Scene
from tracking.frames import ZoneFrame


def _shadowing_drivers_package(where: Path) -> Path:
    """A directory holding some other project's ``drivers`` package, as in the issue."""
    package = where / "drivers" / "sim"
    package.mkdir(parents=True)
    (where / "drivers" / "__init__.py").write_text(
        'raise ImportError("this is another project\'s drivers package")\n')
    (package / "__init__.py").write_text("")
    (package / "process.py").write_text('raise SystemExit("wrong simulator")\n')
    return where


def test_the_rendering_child_ignores_a_drivers_package_in_the_current_directory(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(_shadowing_drivers_package(tmp_path))
    scene = Scene.paper_rig(target_xy_mm=(500.0, 500.0))
    with SceneProcess(scene) as child:
        frame: ZoneFrame = child.measure("left", 16, 1.0, seq=15)
    expected = scene.measure("left", 16, 1.0, seq=15)
    np.testing.assert_array_equal(frame.distance_mm, expected.distance_mm)


def test_ctrl_c_stops_serve_sim_without_a_traceback(tmp_path: Path) -> None:
    cwd = _shadowing_drivers_package(tmp_path / "elsewhere")
    port = free_port()
    args = ["serve", "--sim", "--no-3d", "--port", str(port), "--data-dir", str(tmp_path)]
    with started(args, cwd) as proc:
        def both_sensors_deliver() -> bool:
            try:
                health = httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=2).json()
            except (httpx.HTTPError, ValueError):
                return False
            return all(s["frames"] >= 15 for s in health["sensors"].values())

        wait_until(both_sensors_deliver, 60, "both simulated sensors to deliver frames")
        children = psutil.Process(proc.pid).children(recursive=True)
        assert children, "serve --sim renders the scene in a child process"
        _out, err = ctrl_c(proc)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert "simulator process exited" not in err  # not restarted while shutting down
    assert "Application shutdown complete" in err
    _gone, alive = psutil.wait_procs(children, timeout=5)
    assert not alive


def test_ctrl_c_ends_a_recording_early_and_keeps_a_complete_file(tmp_path: Path) -> None:
    out_file = tmp_path / "session.jsonl.gz"
    args = ["record", str(out_file), "--seconds", "60", "--sim", "random-walk",
            "--data-dir", str(tmp_path)]
    with started(args, tmp_path) as proc:
        wait_until(lambda: out_file.exists() and out_file.stat().st_size > 2000, 60,
                   "the recording to grow")
        out, err = ctrl_c(proc)
    assert proc.returncode == 130, err
    assert err == "" and "(stopped by Ctrl-C)" in out
    with open_recording(out_file) as rec:  # gzip closed properly: every line reads
        frames = list(rec.frames())
    assert len(frames) >= 10
    assert f"{len(frames)} frames" in out


def test_ctrl_c_during_simulate_removes_the_unfinished_file(tmp_path: Path) -> None:
    out_file = tmp_path / "long.jsonl"
    with started(["simulate", str(out_file), "--scenario", "walk", "--seconds", "3600"],
                 tmp_path) as proc:
        wait_until(lambda: out_file.exists() and out_file.stat().st_size > 0, 60,
                   "simulate to start writing")
        _out, err = ctrl_c(proc)
    assert proc.returncode == 130
    assert err.strip() == f"tof-tracker: error: interrupted; removed the unfinished {out_file}"
    assert not out_file.exists()


def test_ctrl_c_anywhere_else_is_one_line_and_status_130(tmp_path: Path) -> None:
    # a command with no Ctrl-C handling of its own, stopped while importing or measuring
    with started(["bench", "--only", "tracking"], tmp_path) as proc:
        wait_until(lambda: bool(psutil.Process(proc.pid).cpu_times().user > 0.3), 30,
                   "the command to get going")
        _out, err = ctrl_c(proc)
    assert proc.returncode == 130
    assert err.strip().splitlines() == ["tof-tracker: interrupted"]
