"""The ``recording`` job: every frame the service reads, written to a recording file.

Frames arrive on the event loop (an acquisition frame listener) and only go into a bounded
queue there; the file is written in a worker thread, so a slow SD card delays the file,
never the acquisition. When the queue is full (the disk fell seconds behind) the oldest
frames are dropped and counted. A recording ends ``done`` when it is stopped
(``POST /api/recording/stop``), when its ``seconds`` are up, when the recordings directory
reaches its budget, or when the zone count changes (a recording has one resolution); a
cancelled one (``DELETE /api/jobs/{id}``) keeps what it wrote.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import logging
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from app.jobs.manager import JobContext, JobKind
from app.recordings.library import RecordingLibrary
from app.service.acquisition import Acquisition
from app.service.control import ControlError
from tracking.frames import ZoneFrame

log = logging.getLogger(__name__)

KIND = "recording"
DEFAULT_SECONDS = 3600.0
"""A recording nobody stops ends after an hour."""
MAX_SECONDS = 86_400.0
QUEUE_FRAMES = 1200
"""Frames held for the writer thread: 10 s of both sensors at 60 Hz."""
WAKE_S = 0.2
"""The writer looks at stop requests and limits at least this often."""


@dataclasses.dataclass
class _Progress:
    frames: int = 0
    dropped: int = 0
    bytes: int = 0
    stopped_by: str = "stop requested"


def default_name() -> str:
    return time.strftime("rec-%Y%m%d-%H%M%S.jsonl", time.gmtime())


def _seconds(value: Any) -> float:
    if value is None:
        return DEFAULT_SECONDS
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            0 < value <= MAX_SECONDS):
        raise ControlError(f"seconds = {value!r}: give a duration in (0, {MAX_SECONDS:g}] s",
                           status=422, fields={"seconds": "must be in (0, 86400]"})
    return float(value)


def recording_kind(acq: Acquisition, library: RecordingLibrary) -> JobKind:
    """Recordings of this service's frames into ``library``."""

    def prepare(params: Mapping[str, Any]) -> dict[str, Any]:
        name = params.get("name") or default_name()
        path = library.new_path(str(name))
        return {"name": path.name, "seconds": _seconds(params.get("seconds"))}

    async def run(ctx: JobContext) -> dict[str, Any]:
        from drivers.recording import RecordingHeader, RecordingWriter

        path = library.new_path(ctx.params["name"])  # checked again: the disk may be full
        seconds = float(ctx.params["seconds"])
        rig = acq.rig
        header = RecordingHeader(resolution=rig.resolution, ranging_hz=acq.settings.ranging_hz,
                                 target_radius_mm=rig.target_radius_mm, sensors=rig.sensors,
                                 meta={"source": acq.mode})
        path.parent.mkdir(parents=True, exist_ok=True)
        used_before = await asyncio.to_thread(library.used_bytes)
        writer = await asyncio.to_thread(RecordingWriter, path, header)
        queue: collections.deque[ZoneFrame] = collections.deque()
        wake = asyncio.Event()
        state = _Progress()
        start_s = time.monotonic()

        def on_frame(frame: ZoneFrame) -> None:  # event loop: O(1), never blocks
            if len(queue) >= QUEUE_FRAMES:
                queue.popleft()
                state.dropped += 1
            queue.append(dataclasses.replace(frame, t_s=max(0.0, frame.t_s - start_s)))
            wake.set()

        def summary() -> dict[str, Any]:
            return {"file": path.name, "frames": state.frames, "bytes": state.bytes,
                    "dropped": state.dropped, "seconds": round(time.monotonic() - start_s, 3),
                    "stopped_by": state.stopped_by}

        acq.frame_listeners.append(on_frame)
        log.info("recording to %s (at most %g s)", path, seconds)
        try:
            while True:
                ctx.partial_result = summary()
                elapsed = time.monotonic() - start_s
                reason = _reason_to_stop(ctx, elapsed, seconds, used_before + state.bytes,
                                         library.max_bytes, rig.resolution,
                                         acq.rig.resolution)
                if reason is not None:
                    state.stopped_by = reason
                    break
                wake.clear()
                if not queue:
                    try:
                        async with asyncio.timeout(WAKE_S):
                            await wake.wait()
                    except TimeoutError:
                        pass
                batch = list(queue)
                queue.clear()
                if batch:
                    state.frames += await asyncio.to_thread(_write, writer, batch,
                                                            rig.resolution)
                    state.bytes = _size(path)
                ctx.progress(min(1.0, elapsed / seconds),
                             f"{state.frames} frames, {state.bytes / 1e6:.2f} MB")
            batch = list(queue)  # what arrived before the stop
            queue.clear()
            state.frames += await asyncio.to_thread(_write, writer, batch, rig.resolution)
        except asyncio.CancelledError:
            state.stopped_by = "cancelled"  # the frames written so far stay in the file
            raise
        finally:
            with contextlib.suppress(ValueError):
                acq.frame_listeners.remove(on_frame)
            writer.close()
            state.bytes = _size(path)
            ctx.partial_result = summary()
            ctx.progress(ctx.job.progress, f"{state.frames} frames in {path.name} "
                         f"({state.stopped_by})")
            log.info("recording %s ended (%s): %d frames", path.name, state.stopped_by,
                     state.frames)
        return summary()

    return JobKind(KIND, run, prepare=prepare)


def _reason_to_stop(ctx: JobContext, elapsed_s: float, seconds: float, used_bytes: int,
                    max_bytes: int, resolution: int, live_resolution: int) -> str | None:
    if ctx.stop_requested.is_set():
        return "stop requested"
    if elapsed_s >= seconds:
        return f"{seconds:g} s recorded"
    if live_resolution != resolution:
        return f"the zone count changed to {live_resolution}"
    if used_bytes >= max_bytes:
        return "recordings_max_mb reached"
    return None


def _write(writer: Any, frames: list[ZoneFrame], resolution: int) -> int:
    """Write a batch (worker thread); frames of another zone count are skipped."""
    n = 0
    for frame in frames:
        if frame.resolution == resolution:
            writer.frame(frame)
            n += 1
    writer.flush()
    return n


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


