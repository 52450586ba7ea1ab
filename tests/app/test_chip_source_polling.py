"""``ChipSource.read`` waits for the chip's next frame without missing one or flooding the bus.

The chip completes a frame every period and keeps only the newest; the source sleeps until
shortly before the next one is due, then polls data-ready. These tests drive it on a virtual
clock with a chip model that counts status reads, so the figures are exact.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from app.service.sources import ChipSource
from tracking.frames import ZoneFrame


class Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def monotonic(self) -> float:
        return self.now_s

    def sleep(self, seconds: float) -> None:
        self.now_s += max(0.0, seconds) + 0.0001  # a wake-up is never exactly on time


@dataclass
class _Data:
    seq: int

    def to_zone_frame(self, sensor_id: str, t_s: float) -> ZoneFrame:
        return ZoneFrame(sensor_id=sensor_id, t_s=t_s, seq=self.seq,
                         distance_mm=np.full(16, 500.0),
                         target_status=np.full(16, 5, np.uint8),
                         nb_target_detected=np.ones(16, np.uint8))


class ChipModel:
    """Frames complete at ``start + (k + 1) * period``; only the newest can be read."""

    def __init__(self, clock: Clock, period_s: float) -> None:
        self.clock, self.period_s = clock, period_s
        self.start_s = clock.now_s
        self.last_read = -1
        self.status_reads = 0

    def newest(self) -> int:
        return int((self.clock.now_s - self.start_s) / self.period_s) - 1

    # the driver API ChipSource uses
    def init(self) -> None: ...
    def set_resolution(self, resolution: int) -> None: ...
    def set_ranging_frequency_hz(self, hz: int) -> None: ...
    def start_ranging(self) -> None: ...
    def stop_ranging(self) -> None: ...

    def check_data_ready(self) -> bool:
        self.status_reads += 1
        self.clock.now_s += 0.0001  # one short I2C transfer
        return self.newest() > self.last_read

    def get_ranging_data(self) -> _Data:
        self.clock.now_s += 0.0005  # the frame read
        self.last_read = self.newest()
        return _Data(seq=self.last_read)


def _source(hz: int, chip_period_s: float, late_s: Callable[[int], float] = lambda n: 0.0,
            ) -> tuple[ChipSource, ChipModel, Clock]:
    """A source on the chip model; its ``n``-th wake-up comes ``late_s(n)`` late."""
    clock = Clock()
    chip = ChipModel(clock, chip_period_s)
    calls = itertools.count(1)

    def sleep(seconds: float) -> None:
        clock.sleep(seconds + late_s(next(calls)))

    source = ChipSource("left", lambda: chip, monotonic=clock.monotonic, sleep=sleep)
    source.open(16, hz)
    return source, chip, clock


@pytest.mark.parametrize("hz", [15, 60])
def test_every_frame_is_read_with_a_few_status_reads_each(hz: int) -> None:
    source, chip, _ = _source(hz, 1.0 / hz)
    seqs = [source.read().seq for _ in range(300)]
    assert np.all(np.diff(seqs) == 1), "a frame was overwritten unread"
    # after the first frame, polling starts 3 ms before the next is due, at 2 ms steps:
    # two or three status reads per frame (polling from the last read would take
    # period / 2 ms: 8 at 60 Hz, 33 at 15 Hz)
    assert chip.status_reads / 300 <= 3.5


def test_wake_ups_late_by_most_of_a_period_still_get_every_frame() -> None:
    # Two of every three wake-ups come 12 ms late (the thread waited for the GIL); a
    # period is 16.7 ms. Anchoring the next wake-up on when data-ready was *seen* would
    # carry each delay into the next frame and lose frames; the bound on when the chip
    # *completed* the frame does not.
    hz = 60
    source, _, _ = _source(hz, 1.0 / hz, late_s=lambda n: 0.012 if n % 3 else 0.0)
    seqs = [source.read().seq for _ in range(300)]
    assert np.all(np.diff(seqs) == 1)


@pytest.mark.parametrize("drift", [0.98, 1.02])
def test_a_chip_clock_a_little_off_its_set_rate_loses_nothing(drift: float) -> None:
    hz = 60
    source, chip, _ = _source(hz, drift / hz)
    seqs = [source.read().seq for _ in range(600)]
    assert np.all(np.diff(seqs) == 1)
    assert chip.status_reads / 600 <= 6.0


def test_a_frame_already_waiting_is_read_at_once() -> None:
    source, chip, clock = _source(15, 1.0 / 15)
    source.read()
    clock.now_s += 0.2  # three periods pass: the newest frame is waiting
    before = clock.now_s
    frame = source.read()
    assert clock.now_s - before < 0.001 and chip.status_reads >= 1
    assert frame.seq == chip.newest()
