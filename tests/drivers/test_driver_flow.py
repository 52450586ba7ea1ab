"""The full driver flow against the emulated chip: boot, configure, range, decode."""

from __future__ import annotations

import errno
import itertools

import numpy as np
import pytest
from driver_support import expected_distance_mm, next_frame
from smbus2 import i2c_msg

from drivers import registers as R
from drivers.buses import AddressPlan, assign_addresses
from drivers.emulator import EmulatedBus
from drivers.errors import SensorNotFound
from drivers.sim.scene import Scene
from drivers.vl53l7cx import VL53L7CX


@pytest.mark.parametrize(("resolution", "hz"), [(16, 60), (64, 15)])
def test_two_sensors_on_separate_buses_report_the_scene(scene, clock, fw1, make_driver,
                                                         resolution, hz):
    # The paper's wiring: one chip at 0x29 on each of two buses.
    drivers = {}
    for sid in ("left", "right"):
        bus = EmulatedBus(scene, sid, clock=clock)
        drv = make_driver(bus, firmware=fw1, bus_label=sid)
        drv.init()
        drv.set_resolution(resolution)
        drv.set_ranging_frequency_hz(hz)
        drv.start_ranging()
        drivers[sid] = drv
    for sid, drv in drivers.items():
        result = next_frame(drv, clock, hz)
        assert result.resolution == resolution
        # Exact to the chip's 0.25 mm encoding: noise=False, int16 quarter-millimetres.
        np.testing.assert_array_equal(result.distance_mm,
                                      expected_distance_mm(scene, sid, resolution))
        truth = scene.measure(sid, resolution, 0.0)
        assert np.abs(result.distance_mm - np.maximum(truth.distance_mm, 0)).max() <= 0.125
        np.testing.assert_array_equal(result.target_status, truth.target_status)
        np.testing.assert_array_equal(result.nb_target_detected, truth.nb_target_detected)
        # sigma: uint16 in 1/128 mm, so within 1/256 mm of the model's value
        assert np.abs(result.range_sigma_mm - truth.range_sigma_mm).max() <= 1 / 256 + 1e-12
        assert np.abs(result.ambient_per_spad - truth.ambient_per_spad).max() <= 1 / 4096 + 1e-9
        assert result.reflectance is None  # not in the service's output set
        frame = result.to_zone_frame(sid, 12.5)
        assert frame.sensor_id == sid and frame.t_s == 12.5 and frame.resolution == resolution
        assert not frame.distance_mm.flags.writeable
    # the two sensors look at the target from opposite corners: their grids differ
    a = next_frame(drivers["left"], clock, hz).distance_mm
    b = next_frame(drivers["right"], clock, hz).distance_mm
    assert not np.array_equal(a, b)


def test_noisy_scene_stays_within_the_models_sigma(clock, fw1, make_driver):
    noisy = Scene.paper_rig(target_xy_mm=(660.0, 330.0), noise=True, failures=False)
    quiet = Scene.paper_rig(target_xy_mm=(660.0, 330.0), noise=False)
    bus = EmulatedBus(noisy, "left", clock=clock)
    drv = make_driver(bus, firmware=fw1)
    drv.init()
    drv.set_ranging_frequency_hz(30)
    drv.start_ranging()
    truth = quiet.measure("left", 16, 0.0)
    valid = truth.valid_mask()
    assert valid.sum() >= 4
    for _ in range(5):
        result = next_frame(drv, clock, 30)
        err = np.abs(result.distance_mm - truth.distance_mm)[valid]
        # Gaussian noise of the model's range sigma: 5 sigma is a 1-in-1.7-million miss.
        assert (err <= 5 * truth.range_sigma_mm[valid] + 0.25).all()


def test_bytes_per_frame_follow_the_enabled_outputs(booted, fw1, make_driver):
    bus, drv = booted
    # Service set at 4x4 with the L5CX 1.x footer (20): start 4 + metadata 16 + common 8
    # + ambient 4+64 + nb_target 4+16 + signal 4+64 + sigma 4+32 + distance 4+32
    # + status 4+16 = 276, + 20 = 296.
    assert drv.bytes_per_frame == 296
    drv.set_resolution(64)
    # 8x8: 28 + (4+256) + (4+64) + (4+256) + (4+128) + (4+128) + (4+64) = 948, + 20 = 968
    assert drv.bytes_per_frame == 968
    drv.start_ranging()
    assert drv.bytes_per_frame == 968
    before = bus.bytes_read
    drv.wait_for_frame()
    drv.get_ranging_data()
    # one 4-byte data-ready read per poll + the frame itself
    assert (bus.bytes_read - before) % 4 == 0 and bus.bytes_read - before >= 968
    minimal = make_driver(bus, firmware=fw1, outputs=())
    minimal.set_resolution(64)
    assert minimal.bytes_per_frame == 316    # protocol notes table: minimal 8x8, L5 1.x
    full = make_driver(bus, firmware=fw1, outputs=R.ALL_OUTPUTS)
    full.set_resolution(64)
    assert full.bytes_per_frame == 1440      # ST's default set incl. motion, L5 1.x


def test_configuration_round_trips_through_the_chip(booted):
    _bus, drv = booted
    drv.set_resolution(64)
    assert drv.get_resolution() == 64
    drv.set_ranging_frequency_hz(12)
    assert drv.get_ranging_frequency_hz() == 12
    drv.set_integration_time_ms(20)
    assert drv.get_integration_time_ms() == 20
    drv.set_sharpener_percent(50)
    assert drv.get_sharpener_percent() == 50 * 255 // 100 * 100 // 255  # 127 -> 49 %
    drv.set_target_order("closest")
    assert drv.get_target_order() == "closest"
    drv.set_ranging_mode("continuous")
    assert drv.get_ranging_mode() == "continuous"
    drv.set_ranging_mode("autonomous")
    assert drv.get_ranging_mode() == "autonomous"


def test_default_configuration_decodes_to_st_defaults(booted):
    # ST's default table: 4x4, 1 Hz, 10 ms, sharpener byte 0x26 (14 %), strongest first.
    _bus, drv = booted
    assert drv.get_resolution() == 16
    assert drv.get_ranging_frequency_hz() == 1
    assert drv.get_integration_time_ms() == 10
    assert drv.get_sharpener_percent() == 0x26 * 100 // 255 == 14
    assert drv.get_target_order() == "strongest"
    assert drv.get_ranging_mode() == "autonomous"


@pytest.mark.parametrize(("resolution", "bad", "limit"), [(16, 61, "1-60 Hz"), (64, 16, "1-15 Hz"),
                                                          (16, 0, "1-60 Hz")])
def test_frequency_outside_the_chip_limits_is_refused(booted, resolution, bad, limit):
    _bus, drv = booted
    drv.set_resolution(resolution)
    with pytest.raises(ValueError, match=limit):
        drv.set_ranging_frequency_hz(bad)


def test_switching_to_8x8_lowers_a_too_high_frequency(booted):
    _bus, drv = booted
    drv.set_ranging_frequency_hz(60)
    drv.set_resolution(64)
    assert drv.get_ranging_frequency_hz() == 15


def test_frames_are_paced_by_the_configured_frequency(booted, clock):
    bus, drv = booted
    drv.set_ranging_frequency_hz(10)
    drv.start_ranging()
    assert not drv.check_data_ready()        # nothing before the first 100 ms period
    # the chip's frame clock starts when its start command completed, 3 ms after the
    # command word was written and before the driver's poll and DCI read came back
    started_s = bus.chip("left").t_start
    assert 0.003 < clock() - started_s < 0.030
    clock.advance(started_s + 0.099 - clock())
    assert not drv.check_data_ready()
    clock.advance(0.002)
    assert drv.check_data_ready()
    assert not drv.check_data_ready()        # same stream count: not new
    first = drv.get_ranging_data()
    clock.advance(0.35)                      # 3.5 periods later, frames 2-4 are done
    assert drv.check_data_ready()
    later = drv.get_ranging_data()
    assert (later.stream_count - first.stream_count) % 255 == 3
    assert later.frames_skipped == 2 and later.seq == first.seq + 3


def test_stop_then_restart_ranging(booted, clock):
    bus, drv = booted
    drv.start_ranging()
    next_frame(drv, clock, 1)
    drv.stop_ranging()
    assert not bus.chip("left").ranging
    drv.start_ranging()
    assert next_frame(drv, clock, 1).resolution == 16


def test_shared_bus_with_lpn_and_address_change(scene, clock, fw1, make_driver):
    # ST's procedure: all LPn low, raise one, move it, raise the next.
    bus = EmulatedBus(scene, sensor_ids=("left", "right"), clock=clock)
    plan = [AddressPlan("left", bus.lpn("left"), 0x30),
            AddressPlan("right", bus.lpn("right"), 0x29)]
    assert assign_addresses(bus, plan, bus_label="1", sleep=clock.advance) == {
        "left": 0x30, "right": 0x29}
    assert bus.chip("left").address == 0x30 and bus.chip("right").address == 0x29
    drivers = {"left": make_driver(bus, 0x30, firmware=fw1, bus_label="1"),
               "right": make_driver(bus, 0x29, firmware=fw1, bus_label="1")}
    for drv in drivers.values():
        drv.init()
        drv.set_resolution(64)
        drv.set_ranging_frequency_hz(15)
        drv.start_ranging()
    for sid, drv in drivers.items():
        result = next_frame(drv, clock, 15)
        np.testing.assert_array_equal(result.distance_mm, expected_distance_mm(scene, sid, 64))
    # LPn low: the chip ignores I2C as Linux sees it (no acknowledge).
    bus.lpn("left").set_value(0)
    with pytest.raises(SensorNotFound, match="bus 1 address 0x30"):
        drivers["left"].check_data_ready()
    # Running the sequence again finds the left chip already at 0x30 and keeps it there.
    assert assign_addresses(bus, plan, sleep=clock.advance)["left"] == 0x30


def test_set_i2c_address_moves_the_chip(booted):
    bus, drv = booted
    drv.set_i2c_address(0x31)
    assert drv.address == 0x31 and drv.is_alive()
    old = VL53L7CX(bus, 0x29)
    with pytest.raises(SensorNotFound):
        old.is_alive()
    with pytest.raises(ValueError, match="0x08-0x77"):
        drv.set_i2c_address(0x78)


def test_firmware_upload_is_chunked_below_the_i2c_dev_limit(scene, clock, fw1, make_driver):
    bus = EmulatedBus(scene, "left", clock=clock)
    with pytest.raises(OSError) as info:
        bus.i2c_rdwr(i2c_msg.write(0x29, bytes(8193)))
    assert info.value.errno == errno.EINVAL
    progress: list[tuple[int, int]] = []
    drv = make_driver(bus, firmware=fw1, chunk_bytes=8192)
    drv.init(progress=lambda done, total: progress.append((done, total)))
    # 8190 payload bytes per message: pages of 32768, 32768, 20480 bytes ->
    # 5 + 5 + 3 = 13 chunks, progress reaching 86016 of 86016.
    assert len(progress) == 13 and progress[-1] == (86016, 86016)
    assert all(b > a for (a, _), (b, _) in itertools.pairwise(progress))
    with pytest.raises(ValueError, match="chunk_bytes"):
        make_driver(bus, firmware=fw1, chunk_bytes=8193)


def test_default_chunks_are_4096_bytes(scene, clock, fw1, make_driver):
    bus = EmulatedBus(scene, "left", clock=clock)
    progress: list[int] = []
    make_driver(bus, firmware=fw1).init(progress=lambda d, t: progress.append(d))
    # 4094 payload bytes per message: ceil(32768/4094)=9, 9, ceil(20480/4094)=6 -> 24
    assert len(progress) == 24


def test_generation_2x_image_uses_2x_ids_footer_and_glare_filter(scene, clock, synthetic_2x,
                                                                 make_driver):
    bundle = synthetic_2x
    bus = EmulatedBus(scene, "left", clock=clock)
    drv = make_driver(bus, firmware=bundle)
    drv.init()
    chip = bus.chip("left")
    assert chip.generation == "2.x"
    glare = chip._host(R.DCI_GLARE_FILTER, 40)
    assert glare[0x25] == 1 and glare[0x26] == 1
    assert R.GEN_IDS["2.x"].single_range in chip.dci        # 0xD964, not 1.x's 0xCD5C
    assert R.GEN_IDS["1.x"].single_range not in chip.dci
    drv.set_resolution(64)
    drv.set_ranging_frequency_hz(15)
    drv.start_ranging()
    assert drv.bytes_per_frame == 948 + 24                   # L7CX footer
    result = next_frame(drv, clock, 15)
    np.testing.assert_array_equal(result.distance_mm, expected_distance_mm(scene, "left", 64))


def test_generation_1x_chip_has_no_glare_filter_write(booted):
    bus, _drv = booted
    assert R.DCI_GLARE_FILTER not in bus.chip("left").dci
