"""Fault injection through the emulated bus, as the reliability work will use it."""

from __future__ import annotations

import errno

import numpy as np
import pytest
from driver_support import expected_distance_mm, next_frame
from smbus2 import i2c_msg

from drivers.buses import AddressPlan, assign_addresses
from drivers.emulator import EmulatedBus
from drivers.errors import BusError, DataError, RangingTimeout, SensorNotFound


@pytest.fixture
def ranging(booted, clock):
    bus, drv = booted
    drv.set_ranging_frequency_hz(10)
    drv.start_ranging()
    next_frame(drv, clock, 10)
    return bus, drv


def test_nack_on_a_read_for_n_transactions(ranging, clock):
    bus, drv = ranging
    # Two NACKs in a row are absorbed by the driver's bounded retry of an idempotent read
    bus.faults.arm("nack_read", "left", count=2)
    before = drv.stats.retries
    assert next_frame(drv, clock, 10).resolution == 16
    assert drv.stats.retries == before + 2
    # a third one in a row is an error (1 try + 2 retries), and the next call is fine again
    bus.faults.arm("nack_read", "left", count=3)
    with pytest.raises(SensorNotFound, match="no acknowledge while reading"):
        drv.check_data_ready()
    assert next_frame(drv, clock, 10).resolution == 16


def test_bus_timeout_until_cleared(ranging, clock):
    bus, drv = ranging
    bus.faults.arm("timeout", "left", count=None)
    for _ in range(3):
        with pytest.raises(BusError, match="ETIMEDOUT"):
            drv.check_data_ready()
    assert bus.faults.active() == ["timeout@left"]
    bus.faults.clear()
    assert next_frame(drv, clock, 10).resolution == 16


def test_stuck_data_ready_then_recovers(ranging, clock):
    bus, drv = ranging
    bus.faults.arm("stuck_data_ready", "left", count=None)
    clock.advance(1.0)
    assert not drv.check_data_ready()       # ten periods later, still the old count
    with pytest.raises(RangingTimeout):
        drv.wait_for_frame(timeout_s=0.5)
    bus.faults.clear("stuck_data_ready")
    assert next_frame(drv, clock, 10).resolution == 16


def test_stream_count_jump(ranging, clock):
    bus, drv = ranging
    bus.faults.arm("stream_jump", "left", by=100)
    clock.advance(0.1)
    assert drv.check_data_ready()
    with pytest.raises(DataError, match="stream count jumped"):
        drv.get_ranging_data()
    # the driver resynchronises on the next frame
    assert next_frame(drv, clock, 10).frames_skipped == 0


def test_power_loss_needs_a_full_reinit(ranging, clock, scene):
    bus, drv = ranging
    bus.faults.arm("power_loss", "left", count=6)     # off for 6 transactions
    for _ in range(2):                                 # each call: 1 try + 2 retries
        with pytest.raises(SensorNotFound):
            drv.check_data_ready()
    # back, in reset state: answers but never streams until re-initialised
    assert drv.is_alive()
    clock.advance(1.0)
    assert not drv.check_data_ready()
    assert not bus.chip("left").ranging and bus.chip("left").image is None
    drv.init()
    drv.set_ranging_frequency_hz(10)
    drv.start_ranging()
    result = next_frame(drv, clock, 10)
    np.testing.assert_array_equal(result.distance_mm, expected_distance_mm(scene, "left", 16))


def test_a_sensor_that_never_comes_back(ranging):
    bus, drv = ranging
    bus.faults.arm("power_loss", "left", count=None)
    for _ in range(5):
        with pytest.raises(SensorNotFound):
            drv.is_alive()
    bus.faults.clear("power_loss")
    assert drv.is_alive()


def test_power_loss_on_a_shared_bus_reverts_the_address(scene, clock, fw1, make_driver):
    bus = EmulatedBus(scene, sensor_ids=("left", "right"), clock=clock)
    plan = [AddressPlan("left", bus.lpn("left"), 0x30),
            AddressPlan("right", bus.lpn("right"), 0x29)]
    assign_addresses(bus, plan, sleep=clock.advance)
    right = make_driver(bus, 0x29, firmware=fw1)
    right.init()
    right.start_ranging()
    bus.faults.arm("power_loss", "left", count=0)       # left reboots at 0x29
    assert bus.chip("left").address == 0x29
    with pytest.raises(SensorNotFound):
        make_driver(bus, 0x30).is_alive()
    # recovery through LPn: the sequence moves it back to 0x30
    assign_addresses(bus, plan, sleep=clock.advance)
    assert bus.chip("left").address == 0x30 and make_driver(bus, 0x30).is_alive()


def test_faults_only_hit_the_named_sensor(scene, clock, fw1, make_driver):
    bus = EmulatedBus(scene, sensor_ids=("left", "right"), clock=clock)
    assign_addresses(bus, [AddressPlan("left", bus.lpn("left"), 0x30),
                           AddressPlan("right", bus.lpn("right"), 0x29)], sleep=clock.advance)
    bus.faults.arm("nack", "left", count=None)
    assert make_driver(bus, 0x29).is_alive()
    with pytest.raises(SensorNotFound):
        make_driver(bus, 0x30).is_alive()
    with pytest.raises(ValueError, match="unknown fault"):
        bus.faults.arm("gremlins")


def test_i2c_dev_limits(scene, clock):
    bus = EmulatedBus(scene, "left", clock=clock)
    with pytest.raises(OSError) as info:
        bus.i2c_rdwr(*[i2c_msg.write(0x29, b"\x00\x00") for _ in range(43)])
    assert info.value.errno == errno.EINVAL
    with pytest.raises(OSError) as info:
        bus.i2c_rdwr(i2c_msg.read(0x52, 1))
    assert info.value.errno == errno.EREMOTEIO
    bus.close()
    with pytest.raises(OSError):
        bus.i2c_rdwr(i2c_msg.read(0x29, 1))


def test_read_pointer_carries_on_across_transactions(scene, clock):
    # stm32duino-style RdMulti: the index is written once, then several reads follow.
    bus = EmulatedBus(scene, "left", clock=clock)
    bus.i2c_rdwr(i2c_msg.write(0x29, b"\x7f\xff\x00"))     # page 0
    bus.i2c_rdwr(i2c_msg.write(0x29, b"\x00\x00"))          # index 0x0000 only
    first, second = i2c_msg.read(0x29, 1), i2c_msg.read(0x29, 1)
    bus.i2c_rdwr(first)
    bus.i2c_rdwr(second)
    assert bytes(first) + bytes(second) == b"\xf0\x02"      # device id, then revision id
    page = i2c_msg.read(0x29, 1)
    bus.i2c_rdwr(i2c_msg.write(0x29, b"\x7f\xff"), page)
    assert bytes(page) == b"\x00"                           # 0x7FFF reads the page back


def test_only_the_last_sensor_may_keep_the_default_address(scene, clock):
    bus = EmulatedBus(scene, sensor_ids=("left", "right"), clock=clock)
    plan = [AddressPlan("left", bus.lpn("left"), 0x29),
            AddressPlan("right", bus.lpn("right"), 0x31)]
    with pytest.raises(ValueError, match="only the last sensor may stay at 0x29"):
        assign_addresses(bus, plan, sleep=clock.advance)
