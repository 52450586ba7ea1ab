"""End-to-end load: the real service in sim mode at full chip rate, N WebSocket clients.

For each chip setting (4x4 at 60 Hz, 8x8 at 15 Hz) a ``tof-tracker serve --sim`` process
(3D scene on) is started on free 127.0.0.1 ports; for each N, N reading clients and one
that never reads connect (``app.benchmarks.loadgen``) and, after a warm-up, everything is measured
for ``--seconds`` (default 5; 3 with ``--quick``, which also only runs N = 1 and 10):

* ``sensor_to_client_ms``: newest sensor frame read -> client receipt (p50/p99/max), on the
  machine's wall clock (server and clients share it);
* ``acquisition_frames_lost``: chip frames overwritten before they were read, per sensor
  (health ``frames_missed``: gaps in the driver's frame counter), over the window;
  ``frames_lost_while_connecting`` the same while the N clients connect at once and warm up;
* ``frames_per_client``: frame messages each reader received (min/median/max) against the
  snapshots published;
* ``server_cpu_percent`` (100 = one core, over the measured window) and ``server_rss_mb``
  of the service process; ``loadgen_cpu_percent`` of the clients (same machine: a saturated
  load generator adds its own queueing to the latency) and the 1-minute load average;
* ``machine_stalls_over_10ms``: wake-ups of a separate do-nothing process
  (``app.benchmarks.stall_probe``) that came over 10 ms late, in the window and while
  connecting: the
  machine stopping everything, which no service can hide (a frame lost then is the
  machine's);
* ``stalled_client_rss_growth_mb``: service RSS at the end of the window minus at its start
  (after connecting and the warm-up), with the never-reading client connected all along.

The server is stopped after each setting, whatever happens. Only 127.0.0.1 is used.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from app.benchmarks.framework import BenchOptions, Figures, benchmark
from app.benchmarks.loadgen import LoadResult, run_load
from app.benchmarks.processes import terminate
from app.benchmarks.stall_probe import parse as parse_stalls

SETTINGS = (("4x4_60hz", 16, 60), ("8x8_15hz", 64, 15))
CLIENTS_FULL = (1, 10, 100, 200)
CLIENTS_QUICK = (1, 10)
TARGETS = {"p99_ms_at_100_clients": 20.0, "acquisition_frames_lost": 0, "rss_mb": 150.0}
START_TIMEOUT_S = 60.0


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


@contextlib.contextmanager
def _server(resolution: int, ranging_hz: int, max_clients: int) -> Iterator[tuple[int, int]]:
    """``serve --sim`` with the 3D scene on; yields (pid, http port); always stopped."""
    port, viser_port = _free_port(), _free_port()
    with tempfile.TemporaryDirectory(prefix="tof-e2e-") as tmp:
        env = {k: v for k, v in os.environ.items() if not k.startswith("TOF_TRACKER_")}
        env.update(TOF_TRACKER_RESOLUTION=str(resolution),
                   TOF_TRACKER_RANGING_HZ=str(ranging_hz),
                   TOF_TRACKER_INTEGRATION_TIME_MS="5",
                   TOF_TRACKER_MAX_WS_CLIENTS=str(max_clients + 8),
                   TOF_TRACKER_DATA_DIR=str(Path(tmp) / "state"),
                   TOF_TRACKER_LOG_LEVEL="warning")
        log_path = Path(tmp) / "serve.log"
        with log_path.open("w") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "app", "serve", "--sim", "--host", "127.0.0.1",
                 "--port", str(port), "--viser-port", str(viser_port)],
                cwd=tmp, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            _wait_ready(proc, port, log_path)
            yield proc.pid, port
        finally:
            terminate(proc, 15)


def _wait_ready(proc: subprocess.Popen[bytes], port: int, log_path: Path) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"serve exited ({proc.returncode}): "
                               f"{log_path.read_text()[-2000:]}")
        with contextlib.suppress(httpx.HTTPError):
            body = httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=2).json()
            if all(s["state"] == "ok" and s["frames"] > 10 for s in body["sensors"].values()):
                return
        time.sleep(0.2)
    raise RuntimeError(f"serve not ready within {START_TIMEOUT_S:g} s")


def _metric(text: str, name: str) -> float:
    """Sum of a Prometheus series over its labels (0 when absent)."""
    total = 0.0
    for match in re.finditer(rf"^{re.escape(name)}(?:{{[^}}]*}})? ([0-9.e+-]+)$", text, re.M):
        total += float(match.group(1))
    return total


def _percentiles_ms(samples: list[float]) -> dict[str, float | None]:
    if not samples:
        return {"p50": None, "p99": None, "max": None}
    arr = np.asarray(samples) * 1e3
    return {"p50": round(float(np.percentile(arr, 50)), 2),
            "p99": round(float(np.percentile(arr, 99)), 2),
            "max": round(float(arr.max()), 2)}


def _lost(health0: dict[str, Any], health1: dict[str, Any]) -> dict[str, int]:
    """Chip frames overwritten before they were read, per sensor, between two healths."""
    return {sid: health1["sensors"][sid]["frames_missed"] - s["frames_missed"]
            for sid, s in health0["sensors"].items()}


def _stall_figures(stalls: list[tuple[float, float]], start_s: float,
                   end_s: float) -> dict[str, float]:
    """How often, and for how long at most, the machine stopped running the probe."""
    inside = [ms for at, ms in stalls if start_s <= at <= end_s]
    return {"count": len(inside), "max_ms": round(max(inside, default=0.0), 1)}


def _one_load(pid: int, port: int, readers: int, seconds: float) -> Figures:
    import psutil

    proc = psutil.Process(pid)
    base = f"http://127.0.0.1:{port}"
    health0 = httpx.get(f"{base}/api/health", timeout=5).json()
    metrics0 = httpx.get(f"{base}/metrics", timeout=5).text
    rss = [proc.memory_info().rss]
    me = psutil.Process()
    cpu: dict[str, float] = {}

    window_rss: list[int] = []
    window_health: list[dict[str, Any]] = []
    window_at_s: list[float] = []
    probe = subprocess.Popen([sys.executable, "-m", "app.benchmarks.stall_probe"],
                             stdout=subprocess.PIPE, text=True)

    async def load_and_sample() -> LoadResult:
        async with httpx.AsyncClient(base_url=base, timeout=5) as client:
            async def window(opening: bool) -> None:
                """CPU, RSS and loss counters over the measured window only."""
                server, loadgen = proc.cpu_percent(None), me.cpu_percent(None)
                window_at_s.append(time.monotonic())
                window_rss.append(proc.memory_info().rss)
                window_health.append((await client.get("/api/health")).json())
                if not opening:
                    cpu.update(server=server, client=loadgen)

            task = asyncio.create_task(run_load(f"ws://127.0.0.1:{port}/ws", readers,
                                                seconds, on_window=window))
            while not task.done():
                await asyncio.sleep(0.5)
                rss.append(proc.memory_info().rss)
            return await task

    wall0 = time.monotonic()
    try:
        result = asyncio.run(load_and_sample())
    finally:
        probe.terminate()
        stalls = parse_stalls(probe.communicate(timeout=10)[0])
    elapsed = time.monotonic() - wall0
    health1 = httpx.get(f"{base}/api/health", timeout=5).json()
    metrics1 = httpx.get(f"{base}/metrics", timeout=5).text
    sensor_lat = [v for r in result.readers for v in r.sensor_latency_s]
    publish_lat = [v for r in result.readers for v in r.publish_latency_s]
    counts = [r.messages for r in result.readers]
    published = _metric(metrics1, "tof_tracker_snapshots_total") - _metric(
        metrics0, "tof_tracker_snapshots_total")
    rates = {sid: round((health1["sensors"][sid]["frames"] - s["frames"]) / elapsed, 1)
             for sid, s in health0["sensors"].items()}
    faults = {sid: {k: health1["sensors"][sid][k] - s[k] for k in ("errors", "reinits")}
              for sid, s in health0["sensors"].items()}
    return {
        "clients": readers, "stalled_clients": int(result.stalled),
        "seconds": round(result.measured_s, 2),
        "sensor_to_client_ms": _percentiles_ms(sensor_lat),
        "publish_to_client_ms": _percentiles_ms(publish_lat),
        "frames_per_client": {"min": min(counts), "median": statistics.median(counts),
                              "max": max(counts)},
        "frames_per_client_hz": round(statistics.median(counts) / result.measured_s, 1),
        "snapshots_published_hz": round(published / elapsed, 1),
        "clients_closed_early": sum(r.closed_early is not None for r in result.readers),
        "acquisition_frames_lost": _lost(window_health[0], window_health[-1]),
        "frames_lost_while_connecting": _lost(health0, window_health[0]),
        "acquisition_rate_hz": rates,
        "sensor_faults": faults,
        "ws_dropped_sends": int(_metric(metrics1, "tof_tracker_ws_dropped_sends_total")
                                - _metric(metrics0, "tof_tracker_ws_dropped_sends_total")),
        "machine_stalls_over_10ms": {
            "window": _stall_figures(stalls, window_at_s[0], window_at_s[-1]),
            "connecting": _stall_figures(stalls, wall0, window_at_s[0])},
        "server_cpu_percent": round(cpu["server"], 1),
        "loadgen_cpu_percent": round(cpu["client"], 1),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "server_rss_mb": {"start": round(window_rss[0] / 2**20, 1),
                          "end": round(window_rss[-1] / 2**20, 1),
                          "max": round(max(rss + window_rss) / 2**20, 1)},
        "stalled_client_rss_growth_mb": round((window_rss[-1] - window_rss[0]) / 2**20, 1),
    }


@benchmark("e2e")
def end_to_end(options: BenchOptions) -> Figures:
    """Service in sim mode at full chip rate, N WebSocket clients: latency, loss, CPU, RSS."""
    clients = CLIENTS_QUICK if options.quick else CLIENTS_FULL
    seconds = options.seconds or (3.0 if options.quick else 5.0)
    out: Figures = {"seconds_per_load": seconds, "targets": TARGETS,
                    "cpu_count": os.cpu_count()}
    for name, resolution, hz in SETTINGS:
        runs: Figures = {}
        with _server(resolution, hz, max(clients) + 1) as (pid, port):
            for n in clients:
                runs[f"n_{n}"] = _one_load(pid, port, n, seconds)
        out[name] = runs
    out["met"] = _verdicts(out, clients)
    return out


def _verdicts(out: Figures, clients: tuple[int, ...]) -> Figures:
    """Each target against the figures (None where this run did not measure it)."""
    runs = [r for name, _, _ in SETTINGS for r in out[name].values()]
    at_100 = [out[name]["n_100"]["sensor_to_client_ms"]["p99"] for name, _, _ in SETTINGS
              if "n_100" in out[name]]
    lost = [v for r in runs for key in ("acquisition_frames_lost", "frames_lost_while_connecting")
            for v in r[key].values()]
    return {
        "p99_ms_at_100_clients": (None if not at_100 or None in at_100 else
                                  max(at_100) <= TARGETS["p99_ms_at_100_clients"]),
        "acquisition_frames_lost": (None if not lost or None in lost else
                                    max(lost) <= TARGETS["acquisition_frames_lost"]),
        "rss_mb": max(r["server_rss_mb"]["max"] for r in runs) <= TARGETS["rss_mb"],
    }
