"""The sensors' reading threads keep reading while the event loop is busy (issue 6: Load).

Each sensor's worker thread runs its read loop itself and hands frames to the event loop
through ``FrameHandoff``; a loop that is blocked (fanning out to many WebSocket clients)
delays their processing but must not make the chip overwrite an unread frame.

The emulated chips keep real time (wire time, their own frame clock), so a frame can also be
lost because the machine itself stopped running the test for longer than a frame period;
only the gaps no such stall explains are the code's (``tests/machine_stalls.py``).
"""

from __future__ import annotations

import asyncio
import itertools
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from machine_stalls import MachineStalls, machine_stalls, missed, unexplained_holes
from service_support import frozen_heap
from svc_helpers import FAST_BACKOFF, make_settings, static_rig

from app.service.acquisition import FrameHandoff
from app.web.main import Service
from tracking.frames import ZoneFrame


@pytest.fixture(autouse=True)
def _quiet_heap() -> Iterator[None]:
    """These tests count chip frames: no full collection of the runner's heap mid-test."""
    with frozen_heap():
        yield


@pytest.fixture
def stalls() -> Iterator[MachineStalls]:
    with machine_stalls() as probe:
        yield probe

def _frame(seq: int) -> ZoneFrame:
    return ZoneFrame(sensor_id="left", t_s=float(seq), seq=seq,
                     distance_mm=np.full(16, 500.0), target_status=np.full(16, 5, np.uint8),
                     nb_target_detected=np.ones(16, np.uint8))


Seen = dict[str, list[tuple[int, float]]]
"""Per sensor, ``(seq, read at)`` of every frame the service delivered."""


def _watched(settings: Any, rig: Any) -> tuple[Service, Seen]:
    """A service (no 3D) on ``rig`` and, per sensor, every frame it delivers."""
    svc = Service(settings, "sim", settings.rig(), lambda: rig.sources, backoff=FAST_BACKOFF,
                  enable_3d=False)
    seen: Seen = {"left": [], "right": []}
    svc.acquisition.frame_listeners.append(
        lambda f: seen[f.sensor_id].append((f.seq, f.t_s)))
    return svc, seen


async def _until_each_has(seen: Seen, frames: int, timeout_s: float) -> None:
    async with asyncio.timeout(timeout_s):
        while min(len(v) for v in seen.values()) < frames:
            await asyncio.sleep(0.05)


async def test_handoff_keeps_order_wakes_once_per_batch_and_bounds_its_queue() -> None:
    loop = asyncio.get_running_loop()
    wakes: list[int] = []
    handoff = FrameHandoff(loop, lambda: wakes.append(1), max_frames=3)
    # Five frames from another thread while the loop is not looking: the queue holds 3,
    # so seq 1 and 2 are coalesced away (5 - 3 = 2) and one wake-up is scheduled.
    pusher = threading.Thread(target=lambda: [handoff.put(_frame(k)) for k in range(1, 6)])
    pusher.start()
    pusher.join()
    await asyncio.sleep(0)  # let the scheduled wake-up run
    frames, coalesced = handoff.take()
    assert [f.seq for f in frames] == [3, 4, 5]
    assert coalesced == 2
    assert len(wakes) == 1
    # after a take the next frame schedules a new wake-up
    assert handoff.put(_frame(6)) is True
    await asyncio.sleep(0)
    assert len(wakes) == 2
    assert [f.seq for f in handoff.take()[0]] == [6]
    # a closed handoff refuses frames, which is how an abandoned thread learns to stop
    handoff.close()
    assert handoff.put(_frame(7)) is False
    assert handoff.take() == ([], 0)


async def test_a_blocked_event_loop_loses_no_chip_frame(tmp_path: Path, firmware: Any,
                                                        stalls: MachineStalls) -> None:
    # 8x8 at 15 Hz: a frame every 66.7 ms; the chip keeps only its newest frame.
    settings = make_settings(tmp_path, resolution=64, ranging_hz=15)
    rig = static_rig(settings, firmware)
    svc, seen = _watched(settings, rig)
    acq = svc.acquisition
    acq.start()
    try:
        await _until_each_has(seen, 3, timeout_s=20)
        before = {sid: h.frames for sid, h in acq.health().items()}
        # Block the event loop three times for 0.3 s (4.5 frame periods each): with one
        # executor round-trip per frame, each block would cost at least 3 chip frames.
        for _ in range(3):
            time.sleep(0.3)
            await asyncio.sleep(0.1)
        await _until_each_has(seen, 20, timeout_s=5)
    finally:
        await acq.stop()
    health = acq.health()
    for sid, frames in seen.items():
        assert health[sid].state == "ok" and health[sid].errors == 0
        # every chip frame arrived, in order: the chip's frame counter has no hole that a
        # machine stall does not explain (the blocks above are the loop's, not the machine's)
        holes = unexplained_holes(frames, stalls, 1 / 15, f"sensor-{sid}")
        assert holes == [], f"{sid}: chip frames lost between {holes}"
        # and each was counted once: frames read = frames the listener saw (none coalesced)
        assert health[sid].frames == len(frames)
        assert health[sid].frames - before[sid] >= 17  # 20 seen, at most 3 before the blocks
        assert health[sid].frames_missed == missed(frames)


class _StallsOnce:
    """A source whose reading thread stalls once, before its ``at``-th read."""

    def __init__(self, inner: Any, at: int, stall_s: float) -> None:
        self.inner, self.at, self.stall_s, self.reads = inner, at, stall_s, 0
        self.sensor_id = inner.sensor_id
        self.stalled: tuple[float, float] | None = None
        """When the thread stalled (monotonic start, end)."""

    @property
    def bytes_per_frame(self) -> int | None:
        value: int | None = self.inner.bytes_per_frame
        return value

    def open(self, resolution: int, ranging_hz: int) -> None:
        self.inner.open(resolution, ranging_hz)

    def read(self) -> ZoneFrame:
        self.reads += 1
        if self.reads == self.at:
            start_s = time.monotonic()
            time.sleep(self.stall_s)
            self.stalled = (start_s, time.monotonic())
        frame: ZoneFrame = self.inner.read()
        return frame

    def close(self) -> None:
        self.inner.close()


async def test_frames_the_chip_overwrote_are_counted_as_missed(
        tmp_path: Path, firmware: Any, stalls: MachineStalls) -> None:
    # 4x4 at 30 Hz: a reading thread that stalls for 0.2 s (6 periods) comes back to the
    # chip's newest frame, so 4 to 6 frames were overwritten unread; health and /metrics
    # say so for that sensor only (and for any frame a machine stall cost either sensor).
    settings = make_settings(tmp_path, resolution=16, ranging_hz=30)
    rig = static_rig(settings, firmware)
    stalling = _StallsOnce(rig.sources["left"], at=10, stall_s=0.2)
    rig.sources["left"] = stalling
    svc, seen = _watched(settings, rig)
    acq = svc.acquisition
    acq.start()
    try:
        await _until_each_has(seen, 20, timeout_s=20)
    finally:
        await acq.stop()
    health = acq.health()
    period_s = 1 / 30
    # the reading thread's own stall cost 4-6 frames; any other hole is a machine stall's
    assert stalling.stalled is not None
    start_s, end_s = stalling.stalled
    left = seen["left"]
    own = [(a, b) for (a, t_a), (b, t_b) in itertools.pairwise(left)
           if t_a <= start_s and t_b >= end_s]
    assert len(own) == 1 and 4 <= own[0][1] - own[0][0] - 1 <= 6
    assert [h for h in unexplained_holes(left, stalls, period_s, "sensor-left")
            if h not in own] == []
    assert unexplained_holes(seen["right"], stalls, period_s, "sensor-right") == []
    for sid in ("left", "right"):   # every frame lost is counted, the machine's included
        assert health[sid].frames_missed == missed(seen[sid])
        exported = svc.metrics.registry.get_sample_value("tof_tracker_frames_missed_total",
                                                         {"sensor": sid})
        assert exported == missed(seen[sid])
    assert health["left"].errors == 0 and health["left"].state == "ok"

