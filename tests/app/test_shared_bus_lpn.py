"""Several sensors on one bus: LPn bring-up at start and re-addressing after a power loss,
through the service's real chip sources, driver and emulated chips."""

from __future__ import annotations

import numpy as np
import pytest

from app.config import load_settings
from app.service.bus_pool import BusPool
from app.service.sources import chip_sources
from drivers.emulator import EmulatedBus
from drivers.firmware import load_firmware
from drivers.sim.scene import Scene


@pytest.fixture
def shared():
    scene = Scene.paper_rig(target_xy_mm=(450.0, 500.0), noise=False)
    bus = EmulatedBus(scene, sensor_ids=("left", "right"), bus_label="1")
    # Both chips start powered with LPn high: both answer at 0x29, as after power-up.
    settings = load_settings({"sensors": [
        {"id": "left", "bus": 1, "address": 0x30, "lpn_gpio": 17},
        {"id": "right", "bus": 1, "address": 0x29, "lpn_gpio": 27, "x_mm": 940,
         "yaw_deg": 135}]}, use_env=False, search_default_files=False).settings
    pool = BusPool(settings.sensors, open_bus=lambda n: bus,
                   open_lpn=lambda cfg: bus.lpn(cfg.id), sleep=lambda s: None)
    sources = chip_sources(settings, load_firmware(use_env=False), pool=pool)
    yield bus, sources
    for src in sources.values():
        src.close()


def test_both_sensors_on_one_bus_get_their_addresses_and_range(shared):
    bus, sources = shared
    for src in sources.values():
        src.open(16, 15)
    assert bus.chip("left").address == 0x30 and bus.chip("right").address == 0x29
    frames = {sid: src.read() for sid, src in sources.items()}
    for sid, frame in frames.items():
        assert frame.sensor_id == sid and frame.resolution == 16
        assert np.count_nonzero(frame.valid_mask()) >= 1
    # Each chip answers from its own viewpoint: the two grids differ.
    assert not np.array_equal(frames["left"].distance_mm, frames["right"].distance_mm)


def test_sensor_that_lost_power_is_moved_back_to_its_address_on_reinit(shared):
    bus, sources = shared
    for src in sources.values():
        src.open(16, 15)
    # The left chip loses power: it comes back in reset at 0x29 (clashing with "right"),
    # and stays silent for its first 6 transactions there (more than the driver's two
    # retries of an idempotent transfer absorb).
    bus.faults.arm("power_loss", sensor_id="left", count=6)
    with pytest.raises(Exception):  # noqa: B017 - any fault; the acquisition loop retries
        sources["left"].read()
    assert bus.chip("left").address == 0x29
    attempts = 0
    while True:  # what the acquisition loop does, with its backoff between attempts
        attempts += 1
        try:
            sources["left"].open(16, 15)
            break
        except Exception:
            assert attempts < 5
    assert attempts > 1  # the outage was real
    assert bus.chip("left").address == 0x30 and bus.chip("right").address == 0x29
    assert sources["left"].read().sensor_id == "left"
    assert sources["right"].read().sensor_id == "right"
