"""Each typed error, with the bus and address in its message."""

from __future__ import annotations

import errno

import pytest
from driver_support import next_frame

from drivers.emulator import EmulatedBus
from drivers.emulator_timing import BusTiming
from drivers.errors import (
    BootTimeout,
    BusError,
    DataError,
    DriverError,
    FirmwareError,
    RangingTimeout,
    SensorNotFound,
    WrongDevice,
    from_oserror,
)
from drivers.firmware import make_bundle


def test_missing_chip_is_sensor_not_found_naming_bus_and_address(scene, clock, fw1,
                                                                  make_driver):
    bus = EmulatedBus(scene, "left", clock=clock)
    drv = make_driver(bus, 0x33, firmware=fw1, bus_label="1")
    with pytest.raises(SensorNotFound) as info:
        drv.init()
    assert str(info.value).startswith("bus 1 address 0x33: no acknowledge")
    assert info.value.bus == "1" and info.value.address == 0x33


@pytest.mark.parametrize("code", [errno.ENXIO, errno.EREMOTEIO])
def test_both_linux_nack_errnos_mean_not_found(scene, clock, make_driver, code):
    bus = EmulatedBus(scene, "left", clock=clock, nack_errno=code)
    with pytest.raises(SensorNotFound):
        make_driver(bus, 0x2A).is_alive()


def test_oserror_mapping_is_in_one_place():
    assert isinstance(from_oserror("0", 0x29, OSError(errno.ETIMEDOUT, "t"), "x"), BusError)
    assert isinstance(from_oserror("0", 0x29, OSError(errno.EIO, "io"), "x"), BusError)
    assert isinstance(from_oserror("0", 0x29, OSError(errno.ENXIO, "n"), "x"), SensorNotFound)
    assert issubclass(SensorNotFound, DriverError) and issubclass(RangingTimeout, DriverError)


def test_wrong_device_id(scene, clock, fw1, make_driver):
    bus = EmulatedBus(scene, "left", clock=clock, device_id=0xEA, revision_id=0x10)
    drv = make_driver(bus, firmware=fw1, bus_label="0")
    assert not drv.is_alive()
    with pytest.raises(WrongDevice, match=r"bus 0 address 0x29: device id 0xea revision 0x10"):
        drv.init()


def test_missing_firmware_says_how_to_get_one(scene, clock, make_driver):
    drv = make_driver(EmulatedBus(scene, "left", clock=clock), firmware=None)
    with pytest.raises(FirmwareError, match=r"sparkfun-qwiic-vl53l5cx.*firmware import"):
        drv.init()


def test_any_complete_image_boots_like_on_silicon(scene, clock, fw1, make_driver):
    # The chip has no list of hashes: a modified image of the right size runs (what it then
    # computes is the firmware's business); the dialect is inferred from the host's ids.
    image = bytearray(fw1.image)
    image[1000] ^= 0xFF
    odd = make_bundle(bytes(image), fw1.default_config, fw1.xtalk, fw1.nvm_cmd,
                      source="flipped", generation="1.x")
    bus = EmulatedBus(scene, "left", clock=clock)
    drv = make_driver(bus, firmware=odd)
    drv.init()
    chip = bus.chip("left")
    assert chip.image is not None and chip.image.generation is None
    assert chip.generation == "1.x"            # from the PIPE_CONTROL id init wrote
    drv.start_ranging()
    # unknown image: the chip frames with the L7CX 24-byte footer, and the driver takes
    # the chip's size (the table said 20 for a user 1.x image)
    assert drv.bytes_per_frame == 296 - 20 + 24
    assert next_frame(drv, clock, 1).resolution == 16


def test_boot_rom_that_never_answers_is_a_boot_timeout(scene, clock, fw1, make_driver):
    bus = EmulatedBus(scene, "left", clock=clock)
    bus.faults.arm("boot_hang", "left", count=None)
    start = clock()
    with pytest.raises(BootTimeout, match=r"boot ROM.*over 200 polls"):
        make_driver(bus, firmware=fw1, bus_label="1").init()
    # ST's poll: 201 reads of one byte, each followed by its 10 ms wait, after the 101 ms
    # of reboot waits; each read costs its wire time at 1 MHz (index write + 1-byte read)
    poll_s = 0.010 + BusTiming().transfer_s([2, 1])
    assert poll_s == pytest.approx(0.010 + 50e-6 + (28 + 19 + 1) / 1e6)
    # the ~30 single-byte writes before the poll add about 3 ms
    assert clock() - start == pytest.approx(0.101 + 201 * poll_s, abs=0.004)
    bus.faults.clear("boot_hang")
    make_driver(bus, firmware=fw1).init()   # and it boots once the chip behaves


def test_no_frame_in_time_is_a_ranging_timeout(booted, clock):
    bus, drv = booted
    drv.start_ranging()
    bus.faults.arm("stuck_data_ready", "left", count=None)
    start = clock()
    with pytest.raises(RangingTimeout, match=r"no new frame within 3\.00 s"):
        drv.wait_for_frame()                 # 1 Hz: three periods
    assert clock() - start >= 3.0


def test_corrupted_header_is_a_data_error(booted, clock):
    bus, drv = booted
    drv.start_ranging()
    bus.faults.arm("corrupt_header", "left", count=1)
    clock.advance(1.0)
    assert drv.check_data_ready()
    with pytest.raises(DataError, match=r"block header 0x.* at byte \d+ runs past"):
        drv.get_ranging_data()
    assert next_frame(drv, clock, 1).resolution == 16   # the next frame is clean


def test_get_before_start_is_a_data_error(booted):
    _bus, drv = booted
    with pytest.raises(DataError, match="before start_ranging"):
        drv.get_ranging_data()
