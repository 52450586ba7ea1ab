"""CPU the 3D scene costs the service at full chip rate, with and without a viewer.

The acquisition side is played by this thread publishing pre-built simulator snapshots at
the chip's rate (60 Hz at 4x4, 15 Hz at 8x8); the scene renders at most ``scene3d_max_hz``.
The figure is process CPU (all threads: our publisher and viser's serialising loop) per
second of wall time, minus the same publishing loop without a scene. A viewer is a
separate process speaking viser's protocol, so its own CPU is not counted.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time

import viser

from app.benchmarks.framework import BenchOptions, Figures, benchmark
from app.config import _bare_settings
from app.scene3d.server import Scene3D
from app.service.snapshot import SensorHealth, Snapshot
from drivers.sim.scene import Scene
from tracking.result import TrackResult

CASES = ((16, 60), (64, 15))
"""(zones, chip rate Hz): the fastest rate the chip allows at each resolution."""

_CLIENT = r"""
import sys, msgspec, websockets.sync.client as c
ws = c.connect(sys.argv[1], subprotocols=[sys.argv[2]], max_size=None)
ws.send(msgspec.msgpack.encode({"type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (0.5, -1.0, 1.0), "fov": 1.0, "near": 0.01, "far": 100.0,
    "image_height": 800, "image_width": 1280, "look_at": (0.5, 0.5, 0.0),
    "up_direction": (0.0, 0.0, 1.0)}))
while True:
    ws.recv()
"""


def _snapshots(resolution: int, hz: int, count: int) -> list[Snapshot]:
    """A target walking a circle in the frame, frames from the simulator (noise on)."""
    settings = _bare_settings(resolution=resolution, ranging_hz=hz)
    rig = settings.rig()
    out: list[Snapshot] = []
    trail: list[tuple[float, float]] = []
    for i in range(count):
        angle = 2 * math.pi * i / count
        x, y = 470 + 250 * math.cos(angle), 480 + 250 * math.sin(angle)
        sim = Scene.paper_rig(target_xy_mm=(x, y), seed=i)
        frames = {s.id: sim.measure(s.id, resolution, i / hz, seq=i) for s in rig.sensors}
        trail = [*trail[-99:], (x, y)]
        result = TrackResult(t_s=i / hz, estimator="best", valid=True, x_mm=x, y_mm=y,
                             sigma_mm=15.0)
        out.append(Snapshot(seq=i, t_s=i / hz, wall_time=time.time(), mode="sim", rig=rig,
                            frames=dict(frames), result=result, trail_mm=tuple(trail),
                            health={s.id: SensorHealth(s.id, "ok") for s in rig.sensors}))
    return out


def _drive(snapshots: list[Snapshot], hz: int, seconds: float,
           scene: Scene3D | None) -> tuple[float, int]:
    """Publish at ``hz`` for ``seconds``; return (process CPU seconds used, published)."""
    period = 1.0 / hz
    cpu0, start = time.process_time(), time.perf_counter()
    n = 0
    while (now := time.perf_counter()) - start < seconds:
        if scene is not None:
            scene.publish(snapshots[n % len(snapshots)])
        n += 1
        time.sleep(max(0.0, start + n * period - now))
    return time.process_time() - cpu0, n


def _with_client(scene: Scene3D) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen([sys.executable, "-c", _CLIENT, f"ws://127.0.0.1:{scene.port}",
                             "viser-v" + viser.__version__],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10.0
    while not scene.server.get_clients() and time.monotonic() < deadline:
        time.sleep(0.05)
    return proc


@benchmark("scene3d")
def scene_cpu(options: BenchOptions) -> Figures:
    """Scene CPU (% of one core) at 60 Hz 4x4 and 15 Hz 8x8 input, 0 and 1 viewers."""
    seconds = options.seconds or (1.0 if options.quick else 3.0)
    out: Figures = {"seconds_per_run": seconds}
    for resolution, hz in CASES:
        settings = _bare_settings(resolution=resolution, ranging_hz=hz)
        snaps = _snapshots(resolution, hz, 12 if options.quick else 60)
        base_cpu, _ = _drive(snaps, hz, seconds, None)
        case: Figures = {"input_hz": hz, "max_render_hz": settings.scene3d_max_hz,
                         "baseline_cpu_pct": round(100 * base_cpu / seconds, 2)}
        for viewers in (0, 1):
            scene = Scene3D(settings, settings.rig(), None, host="127.0.0.1", port=0)
            scene.start()
            client = _with_client(scene) if viewers else None
            try:
                rendered0 = scene.rendered
                cpu, published = _drive(snaps, hz, seconds, scene)
                rendered = scene.rendered - rendered0
                connected = len(scene.server.get_clients())
            finally:
                if client is not None:
                    client.terminate()
                    client.wait(timeout=10)
                scene.stop()
            case[f"{viewers}_viewers"] = {
                "scene_cpu_pct_of_one_core": round(100 * (cpu - base_cpu) / seconds, 2),
                "process_cpu_pct": round(100 * cpu / seconds, 2),
                "published_hz": round(published / seconds, 1),
                "rendered_hz": round(rendered / seconds, 1),
                "viewers_connected": connected,
            }
        out[f"{'4x4' if resolution == 16 else '8x8'}_at_{hz}hz"] = case
    return out
