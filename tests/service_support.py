"""Shared by the tests that run the service: its settings, and a heap as quiet as serve's."""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from app.config import Settings, load_settings
from drivers.recording import RecordingHeader, RecordingWriter
from tracking.frames import ZoneFrame
from tracking.geometry import SensorPose


def make_settings(tmp_path: Path, **values: Any) -> Settings:
    """Settings from keywords only (no env, no files), state kept in ``tmp_path``, no 3D."""
    values.setdefault("data_dir", tmp_path)
    values.setdefault("enable_3d", False)
    return load_settings(values, use_env=False, search_default_files=False).settings


@contextmanager
def frozen_heap() -> Iterator[None]:
    """Exempt everything allocated so far from garbage collection, as ``serve`` does at
    start-up: a full collection of the test runner's whole heap stalls every thread for
    tens of milliseconds, long enough to lose a chip frame in a test that counts them."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def write_clock_recording(path: Path, seconds: float = 6.0, hz: int = 10) -> Path:
    """A recording of two 4x4 sensors at ``hz`` whose zone 0 reads the recording time:
    1000 mm + 100 mm per second (so what a replay plays can be read back)."""
    sensors = (SensorPose("left", 0.0, 0.0, 0.0, 45.0),
               SensorPose("right", 940.0, 0.0, 0.0, 135.0))
    header = RecordingHeader(resolution=16, ranging_hz=hz, sensors=sensors)
    with RecordingWriter(path, header) as writer:
        for n in range(int(seconds * hz)):
            t = n / hz
            distance = np.full(16, 800.0)
            distance[0] = 1000.0 + 100.0 * t
            for pose in sensors:
                writer.frame(ZoneFrame(pose.id, t, n, distance, np.full(16, 5, np.uint8),
                                       np.ones(16, np.uint8)))
    return path


def replay_app(settings: Settings, path: Path, **create_app_kwargs: Any) -> Any:
    """The service replaying ``path``, built as ``serve --replay`` builds it."""
    from app.service.sources import ReplaySource, ReplayTimeline
    from app.web.main import create_app

    timeline = ReplayTimeline(path)
    ids = timeline.header.sensor_ids
    return create_app(settings, "replay", rig=timeline.header.rig(),
                      sources=lambda: {sid: ReplaySource(sid, timeline) for sid in ids},
                      **create_app_kwargs)
