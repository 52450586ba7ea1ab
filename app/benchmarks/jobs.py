"""Jobs: what a running job costs the acquisition, and how fast a recording can be written.

The service runs in this process on the simulated rig at 4x4 / 60 Hz (the highest frame
rate; the scene renders in a child process, as ``serve --sim`` does). For ``--seconds``
each (default 4; 2 with ``--quick``) it measures, idle, while background captures run back
to back, and while a recording runs:

* ``snapshots_per_s`` and ``frames_missed`` (chip frames overwritten before they were read,
  both sensors): a job that held up the event loop would show as fewer snapshots and
  missed frames;
* ``accept_ms``: ``POST``-equivalent submit to the job's first ``running`` change (p50/max);
* for the recording: frames written and dropped (queue full).

``writer_frames_per_s``: frames the recording writer thread writes per second, plain and
gzip (a 4x4 rig at 60 Hz produces 120 a second).
"""

from __future__ import annotations

import asyncio
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.benchmarks.framework import BenchOptions, Figures, benchmark


def _writer_rate(path: Path, frames: int) -> float:
    from app.recordings.recorder import _write
    from drivers.recording import RecordingHeader, RecordingWriter
    from tracking.frames import ZoneFrame
    from tracking.geometry import Rig

    rig = Rig.paper()
    rng = np.random.default_rng(0)
    batch = [ZoneFrame(rig.sensors[i % 2].id, i / 120, i // 2,
                       rng.integers(200, 2000, 16).astype(float), np.full(16, 5, np.uint8),
                       np.ones(16, np.uint8), range_sigma_mm=rng.uniform(1, 9, 16))
             for i in range(frames)]
    header = RecordingHeader(resolution=16, ranging_hz=60, sensors=rig.sensors)
    with RecordingWriter(path, header) as writer:
        start = time.perf_counter()
        for i in range(0, frames, 12):  # the recorder writes batches of a few frames
            _write(writer, batch[i:i + 12], 16)
        return frames / (time.perf_counter() - start)


async def _phase(service: Any, seconds: float, job: str | None) -> Figures:
    acq, jobs = service.acquisition, service.jobs
    accept: list[float] = []
    started: dict[str, float] = {}

    def on_change(j: Any) -> None:
        if j.state == "running" and j.id in started:
            accept.append((time.perf_counter() - started.pop(j.id)) * 1e3)

    jobs.listeners.append(on_change)
    missed0 = sum(h.frames_missed for h in acq.health().values())
    snaps0 = service.hub.latest.seq
    end = time.monotonic() + seconds
    last = None
    try:
        while time.monotonic() < end:
            if job is not None and (last is None or last.terminal):
                t0 = time.perf_counter()
                last = jobs.submit(job, {"seconds": seconds + 5} if job == "recording" else {})
                started[last.id] = t0
            await asyncio.sleep(0.05)
        result = None
        if last is not None and not last.terminal:
            if job == "recording":
                jobs.request_stop(last.id)
            await jobs.wait(last.id, 5.0)
            result = last.result
    finally:
        jobs.listeners.remove(on_change)
    out: Figures = {
        "snapshots_per_s": round((service.hub.latest.seq - snaps0) / seconds, 1),
        "frames_missed": sum(h.frames_missed for h in acq.health().values()) - missed0,
    }
    if accept:
        out["accept_ms"] = {"p50": round(statistics.median(accept), 3),
                            "max": round(max(accept), 3), "jobs": len(accept)}
    if result and job == "recording":
        out["written"] = result.get("frames")
        out["dropped"] = result.get("dropped")
    return out


async def _service_phases(seconds: float, state_dir: Path) -> Figures:
    from app.config import load_settings
    from app.service.sources import sim_rig
    from app.web.main import create_app
    from drivers.firmware import load_firmware

    settings = load_settings({"data_dir": state_dir, "enable_3d": False, "ranging_hz": 60,
                              "integration_time_ms": 5}, use_env=False,
                             search_default_files=False).settings
    rig = sim_rig(settings, load_firmware(None, None, use_env=False), render_process=True)
    try:
        app = create_app(settings, "sim", sources=lambda: rig.sources)
        service = app.state.service
        await service.start()
        try:
            await asyncio.sleep(2.0)  # chips booted and streaming
            return {"idle": await _phase(service, seconds, None),
                    "background_back_to_back": await _phase(service, seconds, "background"),
                    "recording": await _phase(service, seconds, "recording")}
        finally:
            await service.stop()
    finally:
        rig.close()


@benchmark("jobs")
def jobs_figures(options: BenchOptions) -> Figures:
    """Acquisition while jobs run (snapshots, missed frames, accept time); writer speed."""
    seconds = options.seconds or (2.0 if options.quick else 4.0)
    frames = 600 if options.quick else 3000
    with tempfile.TemporaryDirectory(prefix="tof-bench-jobs-") as tmp:
        root = Path(tmp)
        out: Figures = {"rig": "4x4 at 60 Hz, simulated", "seconds_per_phase": seconds}
        out.update(asyncio.run(_service_phases(seconds, root)))
        out["writer_frames_per_s"] = {
            "jsonl": round(_writer_rate(root / "w.jsonl", frames)),
            "jsonl_gz": round(_writer_rate(root / "w.jsonl.gz", frames)),
        }
    return out
