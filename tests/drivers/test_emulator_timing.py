"""The emulator's time: wire time, command latency, the chip's own frame clock.

Each test states the behaviour of silicon it stands for; the numbers come from
``drivers/emulator_timing.py`` (its module doc names the sources).
"""

from __future__ import annotations

import contextlib
import itertools
import time

import numpy as np
import pytest
from driver_support import next_frame
from smbus2 import i2c_msg

from drivers import registers as R
from drivers.emulator import MIN_WAIT_S, EmulatedBus, ManualClock
from drivers.emulator_timing import BusTiming
from drivers.errors import DataError, DuplicateFrame
from drivers.vl53l7cx import VL53L7CX, swap_words


def _dci_read_cmd(index: int, size: int) -> bytes:
    return bytes((index >> 8, index & 0xFF, size >> 4, (size & 0xF) << 4,
                  0, 0, 0, 0x0F, 0x00, 0x02, 0x00, 0x08))


def _read(bus: EmulatedBus, index: int, n: int) -> bytes:
    msg = i2c_msg.read(0x29, n)
    bus.i2c_rdwr(i2c_msg.write(0x29, bytes((index >> 8, index & 0xFF))), msg)
    return bytes(msg)


def test_a_command_leaves_the_old_answer_readable_until_it_completes(booted, clock):
    bus, drv = booted
    drv.set_ranging_frequency_hz(7)          # FREQ_HZ answer now in the mailbox? no: write
    drv.dci_read(R.DCI_TARGET_ORDER, 4)      # the last answer at 0x2C04: TARGET_ORDER
    # A raw DCI read of FREQ_HZ, then the status and answer read at once, as a host that
    # acts on its first read would: the chip still shows the previous command's answer.
    bus.i2c_rdwr(i2c_msg.write(0x29, bytes((0x2F, 0xF4)) + _dci_read_cmd(R.DCI_FREQ_HZ, 4)))
    status = _read(bus, R.UI_CMD_STATUS, 4)
    assert status[1] == 0x03                 # looks done: it is the previous command's
    stale = _read(bus, R.UI_CMD_START, 4)
    assert stale == (R.DCI_TARGET_ORDER << 16 | 0x0040).to_bytes(4, "big")
    clock.advance(0.010)                     # ST's wait between reading and judging
    answer = _read(bus, R.UI_CMD_START, 8)
    assert answer[:4] == (R.DCI_FREQ_HZ << 16 | 0x0040).to_bytes(4, "big")
    assert swap_words(answer[4:8])[1] == 7


def test_read_modify_write_keeps_every_setting(booted):
    # dci_replace reads, patches and writes back: with a stale read it would write another
    # parameter's bytes into this one. Every setter here is a read-modify-write.
    _bus, drv = booted
    drv.set_ranging_frequency_hz(12)
    drv.set_integration_time_ms(20)
    drv.set_sharpener_percent(50)
    drv.set_target_order("closest")
    drv.set_resolution(64)
    assert drv.get_ranging_frequency_hz() == 12
    assert drv.get_integration_time_ms() == 20
    assert drv.get_sharpener_percent() == 49
    assert drv.get_target_order() == "closest"
    assert drv.get_resolution() == 64


def test_a_host_that_skips_st_waits_gets_stale_dci_data(booted, clock):
    # The same driver with ST's 10 ms wait removed (poll_interval_s=0) reads the previous
    # answer as if it were the value asked for.
    bus, drv = booted
    hasty = VL53L7CX(bus, firmware=drv.firmware, sleep=clock.advance, monotonic=clock,
                     poll_interval_s=0.0)
    drv.set_ranging_frequency_hz(9)
    drv.get_integration_time_ms()            # mailbox answer area: INT_TIME
    assert hasty.get_ranging_frequency_hz() != 9
    assert drv.get_ranging_frequency_hz() == 9


@pytest.mark.parametrize(("hz", "boot_s"), [(1_000_000, (0.95, 1.1)),
                                            (400_000, (2.0, 2.3)),
                                            (100_000, (7.9, 8.6))])
def test_boot_takes_the_wire_time_of_the_configured_clock(scene, fw1, hz, boot_s):
    # ~1 s at 1 MHz and ~8 s at 100 kHz: what users of the PyPI port report (protocol
    # notes section 10); almost all of it is the 86016-byte upload.
    clock = ManualClock()
    bus = EmulatedBus(scene, "left", clock=clock, bus_timing=BusTiming(clock_hz=hz))
    VL53L7CX(bus, firmware=fw1, sleep=clock.advance, monotonic=clock).init()
    low, high = boot_s
    assert low < clock() < high
    assert bus.busy_s == pytest.approx(clock() - 0.101 - 10 * 0.010, rel=0.05)


def test_frames_not_read_in_time_are_overwritten(booted, clock):
    bus, drv = booted
    drv.set_ranging_frequency_hz(10)
    drv.start_ranging()
    first = next_frame(drv, clock, 10)
    clock.advance(0.55)                       # five more frames land, unread
    drv.wait_for_frame()
    later = drv.get_ranging_data()
    # read 20 ms into frame 0's successor period; 0.55 s later frame 5 is the newest
    assert (later.stream_count - first.stream_count) % 255 == 5
    assert later.frames_skipped == 4
    assert bus.chip("left").frames_built == 2    # the overwritten ones were never built


def _land_a_frame_between_poll_and_read(bus: EmulatedBus, drv: VL53L7CX,
                                        clock: ManualClock, hz: int) -> None:
    chip = bus.chip("left")
    next_due = chip.t_start + (chip._k_at(clock()) + 2) * chip.period_s
    clock.advance(next_due - clock() - 0.001)   # 1 ms before the next frame lands
    assert drv.check_data_ready() is False
    clock.advance(0.002)
    assert drv.check_data_ready() is True       # frame n
    clock.advance(next_due + chip.period_s + 0.0005 - clock())   # frame n+1 has landed


def test_a_frame_landing_between_poll_and_read_is_not_read_twice(booted, clock):
    # ST takes the stream count from the frame read, so the next poll waits for frame n+2.
    bus, drv = booted
    drv.set_ranging_frequency_hz(10)
    drv.start_ranging()
    next_frame(drv, clock, 10)
    _land_a_frame_between_poll_and_read(bus, drv, clock, 10)
    got = drv.get_ranging_data()
    assert not drv.check_data_ready()           # frame n+1 was that read: nothing new
    clock.advance(0.1)
    assert drv.check_data_ready()
    after = drv.get_ranging_data()
    assert (after.stream_count - got.stream_count) % 255 == 1
    assert after.seq == got.seq + 1 and drv.stats.duplicates == 0


def test_reading_the_same_frame_twice_is_dropped_and_counted(booted, clock):
    # The paper's program read its second sensor without a data-ready check.
    _bus, drv = booted
    drv.start_ranging()
    result = next_frame(drv, clock, 1)
    with pytest.raises(DuplicateFrame, match=f"stream count {result.stream_count} read twice"):
        drv.get_ranging_data()
    assert drv.stats.duplicates == 1
    assert next_frame(drv, clock, 1).seq == result.seq + 1


def test_a_read_running_when_a_frame_lands_is_torn_and_caught(scene, fw1):
    # At 100 kHz an 8x8 frame read takes 87 ms: a frame landing during it changes the
    # bytes from that point on, and ST's header/footer frame-id check catches it.
    clock = ManualClock()
    bus = EmulatedBus(scene, "left", clock=clock, bus_timing=BusTiming(clock_hz=100_000))
    drv = VL53L7CX(bus, firmware=fw1, sleep=clock.advance, monotonic=clock)
    drv.init()
    drv.set_resolution(64)
    drv.set_ranging_frequency_hz(5)
    drv.start_ranging()
    chip = bus.chip("left")
    lands_s = chip.t_start + 2 * chip.period_s          # frame 1
    clock.advance(lands_s - clock() - 0.004)             # 4 ms before frame 1 lands
    assert drv.check_data_ready()                        # frame 0
    with pytest.raises(DataError, match="corrupted frame: header id 1 != footer id 2"):
        drv.get_ranging_data()
    assert drv.stats.corrupt == 1
    clock.advance(lands_s + 0.005 - clock())             # a clean read, well after it
    drv.wait_for_frame()
    assert drv.get_ranging_data().frame_id == 2


def test_the_chips_oscillator_sets_the_frame_rate(scene, fw1):
    from drivers.emulator_timing import ChipTiming

    clock = ManualClock()
    bus = EmulatedBus(scene, "left", clock=clock,
                      chip_timing=ChipTiming(oscillator_ppm=20_000))   # 2 % slow
    drv = VL53L7CX(bus, firmware=fw1, sleep=clock.advance, monotonic=clock)
    drv.init()
    drv.set_ranging_frequency_hz(10)
    drv.start_ranging()
    start_s = bus.chip("left").t_start
    clock.advance(start_s + 10.0 - clock())      # 10 s of host time
    drv.wait_for_frame()
    # 10 s / 0.102 s = 98.04: frame 98 is the newest, not 100
    assert drv.get_ranging_data().stream_count == 97


def test_the_bus_clock_is_validated():
    with pytest.raises(ValueError, match="bus clock"):
        BusTiming(clock_hz=5_000_000)
    # 4096-byte message at 1 MHz: 50 us + (1 + 9 * 4097 + 1) bit times
    assert BusTiming().transfer_s([4096]) == pytest.approx(50e-6 + 36_875e-6)
    assert np.isclose(BusTiming(clock_hz=100_000).byte_s, 90e-6)


def test_data_ready_polls_never_render_a_frame(booted, clock):
    # The status word is a register on silicon; rendering is the emulator's own cost, paid
    # only when the host reads the frame itself.
    bus, drv = booted
    drv.set_ranging_frequency_hz(10)
    drv.start_ranging()
    chip = bus.chip("left")
    polls = 0
    while not drv.check_data_ready():
        clock.advance(0.002)
        polls += 1
    assert polls > 10 and chip.frames_built == 0
    drv.get_ranging_data()
    assert chip.frames_built == 1


class _SlowScene:
    """A scene that takes ``render_s`` of real time per frame (a slow machine's renderer)."""

    def __init__(self, scene, render_s):
        self.scene, self.render_s = scene, render_s

    def measure(self, *args, **kwargs):
        time.sleep(self.render_s)
        return self.scene.measure(*args, **kwargs)


def test_the_emulators_rendering_never_costs_the_chip_a_frame(scene, fw1):
    # Real time, and a renderer that needs 1.5 frame periods per frame (50 ms at 30 Hz):
    # on silicon the chip's MCU does that work while it ranges, so the host must still get
    # every frame. Charged to the chip's clock, each read would come back after the next
    # frame had landed and every third frame or so would be lost.
    bus = EmulatedBus(_SlowScene(scene, 0.050), "left", bus_timing=BusTiming(3_400_000))
    drv = VL53L7CX(bus, firmware=fw1, poll_interval_s=0.004)   # chip latencies are <= 3 ms
    drv.init()
    drv.set_ranging_frequency_hz(30)
    drv.start_ranging()
    streams = []
    while len(streams) + drv.stats.corrupt < 12:
        drv.wait_for_frame()
        with contextlib.suppress(DataError):   # a torn frame (counted in stats.corrupt)
            streams.append(drv.get_ranging_data().stream_count)
    lost = sum((b - a) % 255 - 1 for a, b in itertools.pairwise(streams))
    assert drv.stats.corrupt == 0
    assert lost <= 1      # one frame a stall of the machine itself may cost; unfixed: >= 4
    assert bus.render_credit_s >= 12 * 0.050


def test_polls_in_real_time_take_their_wire_time_in_few_waits(scene, monkeypatch):
    # 200 data-ready-sized reads back to back: the wire is busy for each one's full time
    # (the next starts when the last byte left), but the caller waits only once a
    # millisecond has built up, not 200 times for 0.13 ms (each wait a thread wake-up).
    bus = EmulatedBus(scene, "left")
    waits = []
    real_sleep = time.sleep
    monkeypatch.setattr(time, "sleep", lambda s: (waits.append(s), real_sleep(s)))
    one_s = BusTiming().transfer_s([2, 4])
    start_s = time.monotonic()
    for _ in range(200):
        _read(bus, 0x0000, 4)
    elapsed_s = time.monotonic() - start_s
    assert elapsed_s >= 200 * one_s - MIN_WAIT_S
    assert len(waits) <= 200 * one_s / MIN_WAIT_S + 1
