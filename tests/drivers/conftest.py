"""Fixtures for the driver tests: the real firmware bundle, a manual clock, the real Scene."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from drivers.emulator import EmulatedBus, ManualClock
from drivers.firmware import FirmwareBundle, load_firmware, make_bundle
from drivers.sim.scene import Scene
from drivers.vl53l7cx import VL53L7CX

TARGET_XY_MM = (330.0, 330.0)


@pytest.fixture(scope="session")
def fw1() -> FirmwareBundle:
    """The sparkfun package's VL53L5CX ULD 1.x image (what the paper ran)."""
    return load_firmware(use_env=False)


@pytest.fixture(scope="session")
def synthetic_2x(fw1: FirmwareBundle) -> FirmwareBundle:
    """A made-up 86016-byte image the user declares as ULD 2.x.

    The emulated chip runs any complete image, as silicon does, and learns its dialect from
    the 2.x DCI ids the host writes.
    """
    image = np.random.default_rng(7).integers(0, 256, 0x15000, dtype=np.uint8).tobytes()
    return make_bundle(image, fw1.default_config, fw1.xtalk, fw1.nvm_cmd,
                       source="test image", generation="2.x")


@pytest.fixture(scope="session")
def scene() -> Scene:
    """The real simulated rig, static target, no noise: values are exact."""
    return Scene.paper_rig(target_xy_mm=TARGET_XY_MM, noise=False)


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()


@pytest.fixture
def make_driver(clock: ManualClock) -> Callable[..., VL53L7CX]:
    def make(bus: Any, address: int = 0x29, **kwargs: Any) -> VL53L7CX:
        kwargs.setdefault("bus_label", "t")
        return VL53L7CX(bus, address, sleep=clock.advance, monotonic=clock, **kwargs)
    return make


@pytest.fixture
def booted(scene: Scene, clock: ManualClock, fw1: FirmwareBundle,
           make_driver: Callable[..., VL53L7CX]) -> tuple[EmulatedBus, VL53L7CX]:
    """One emulated chip on its own bus, booted with the 1.x image."""
    bus = EmulatedBus(scene, "left", clock=clock)
    driver = make_driver(bus, firmware=fw1)
    driver.init()
    return bus, driver
