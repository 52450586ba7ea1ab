"""Long runs: the frame counter must not invent lost frames when the chip's count wraps.

The chip's stream count (byte 0 of the result stream) runs 0, 1, ..., 254, 0, ...: 0xFF
means "no frame yet" and is skipped (vl53l7cx-protocol.md, the emulator's result stream).
``ZoneFrame.seq`` counts chip frames and ``frames_skipped`` says how many were missed, so
the acquisition loss figure (issue 6: must be 0) is only right if 254 -> 0 is one step.
"""

from __future__ import annotations

import itertools
from typing import Any

import pytest

from drivers.emulator import EmulatedBus, ManualClock
from drivers.sim.scene import Scene
from drivers.vl53l7cx import VL53L7CX


@pytest.mark.parametrize(("resolution", "hz"), [(16, 60), (64, 15)])
def test_every_frame_read_in_time_is_counted_once(firmware: Any, resolution: int,
                                                  hz: int) -> None:
    clock = ManualClock()
    bus = EmulatedBus(Scene.paper_rig(target_xy_mm=(330.0, 330.0), noise=False), "left",
                      clock=clock)
    driver = VL53L7CX(bus, 0x29, bus_label="t", firmware=firmware, sleep=clock.advance,
                      monotonic=clock)
    driver.init()
    driver.set_resolution(resolution)
    driver.set_ranging_frequency_hz(hz)
    driver.start_ranging()
    seqs, skipped, streams = [], 0, []
    chip = bus.chip("left")
    # 600 frames, each read 1 ms after it lands on the chip's own clock (a read takes wire
    # time, so "a period after the last read" would drift): none missed, so 600 seqs in a
    # row and the stream count wraps twice (255 values: 0..254) on the way.
    for k in range(600):
        clock.advance(chip.t_start + (k + 1) * chip.period_s + 0.001 - clock())
        driver.wait_for_frame()
        frame = driver.get_ranging_data()
        seqs.append(frame.seq)
        streams.append(frame.stream_count)
        skipped += frame.frames_skipped
    assert max(streams) == 254 and 0xFF not in streams  # the wrap really happened
    holes = [(a, b) for a, b in itertools.pairwise(seqs) if b != a + 1]
    assert holes == []
    assert skipped == 0
