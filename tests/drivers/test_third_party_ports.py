"""Ports of ST's ULD written by others boot and range against ``EmulatedBus`` unchanged.

* PyPI ``vl53l5cx`` 1.0.1 (Apache-2.0): a pure-Python transliteration of ST's L5CX ULD
  1.2.0, the driver the paper used; it brings its own firmware image (ULD 1.x dialect) and
  opens ``smbus2.SMBus(bus_id)`` itself, so the test hands it the emulated bus there.
* PyPI ``circuitpython-vl53lxcx`` 0.0.5 (MIT): senseBox's CircuitPython port with ULD 2.x
  DCI ids and its own newer L5CX image, which no table of ours knows; it takes a
  ``busio.I2C``, which ``EmulatedBus`` also is. It polls without waiting between reads and
  sleeps 10 ms after each poll, so it boots only because every read costs wire time.

Their sleeps run on the emulator's virtual clock (``time.sleep`` in their module namespace),
so each boot takes its real ~1 s of bus time in a fraction of a second.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np
import pytest

from drivers.emulator import EmulatedBus, ManualClock
from drivers.sim.scene import Scene

ah = pytest.importorskip("vl53l5cx.vl53l5cx", reason="test extra: pip install vl53l5cx")
cp = pytest.importorskip("vl53lxcx", reason="test extra: pip install circuitpython-vl53lxcx")


@pytest.fixture
def rig() -> tuple[Scene, ManualClock]:
    return Scene.paper_rig(target_xy_mm=(330.0, 330.0), noise=False), ManualClock()


def _truth_mm(scene: Scene, resolution: int) -> np.ndarray:
    truth = scene.measure("left", resolution, 0.0)
    return np.where(truth.nb_target_detected > 0,
                    np.maximum(np.round(truth.distance_mm * 4) / 4, 0), np.nan)


def test_the_papers_pypi_port_boots_with_its_own_1x_image_and_ranges(rig, monkeypatch):
    scene, clock = rig
    bus = EmulatedBus(scene, "left", clock=clock)
    monkeypatch.setattr("smbus2.SMBus", lambda bus_id: bus)
    monkeypatch.setattr(ah.time, "sleep", clock.advance)
    sensor = ah.VL53L5CX()
    assert sensor.is_alive()
    sensor.init()
    chip = bus.chip("left")
    assert chip.generation == "1.x" and chip.image.footer_bytes == 20   # its L5CX 1.2.0 image
    assert 0.9 < clock() < 1.3                  # ~1 s at 1 MHz, as its users report
    sensor.set_resolution(64)
    sensor.set_ranging_frequency_hz(15)
    sensor.start_ranging()
    clock.advance(0.1)
    assert sensor.check_data_ready()
    data = sensor.get_ranging_data()
    got = np.array(data.distance_mm[:64], dtype=float)
    expect = _truth_mm(scene, 64)
    seen = ~np.isnan(expect)
    assert seen.sum() > 10
    np.testing.assert_array_equal(got[seen], expect[seen])
    assert data.silicon_temp_degc == 31


def _let_cp_find_its_image(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """CP locates its .bin by cutting ``__file__`` at the last dot, which breaks on any
    CPython path ("python3.11"); on a CircuitPython board the path has none. Show it its
    own package directory through a path without dots (its code and files unchanged)."""
    link = tmp_path / "vl53lxcx"
    link.symlink_to(Path(cp.__file__).parent)
    monkeypatch.setattr(cp, "__file__", f"{link}/__init__.py")
    monkeypatch.setattr(sys, "path", ["", *sys.path])   # its lookup joins sys.path + "/"


def test_the_circuitpython_port_boots_with_its_own_2x_image_and_ranges(rig, monkeypatch,
                                                                       tmp_path):
    scene, clock = rig
    bus = EmulatedBus(scene, "left", clock=clock)
    monkeypatch.setattr(cp, "sleep", clock.advance)
    _let_cp_find_its_image(monkeypatch, tmp_path)
    sensor = cp.VL53L5CX(bus)                    # EmulatedBus is a busio.I2C too
    assert sensor.init() == 0
    chip = bus.chip("left")
    image = cp.ConfigDataFile("vl53l5cx_fw.bin")
    own = b"".join(image.fw_data(0x1000))
    assert chip.fw_ram == own                   # it uploaded its own image...
    assert hashlib.sha256(own).hexdigest()[:16] not in {"c60c61742a138934",
                                                        "fc5e0c9b712e483b"}
    assert chip.image.generation is None and chip.generation == "2.x"   # ...learnt as 2.x
    sensor.resolution = 16
    sensor.ranging_freq = 30
    assert sensor.ranging_freq == 30
    assert sensor.start_ranging({cp.DATA_DISTANCE_MM, cp.DATA_TARGET_STATUS,
                                 cp.DATA_NB_TARGET_DETECTED}) is True   # 0x5440 check
    clock.advance(1 / 30)
    assert sensor.check_data_ready()
    data = sensor.get_ranging_data()
    got = np.array(data.distance_mm, dtype=float)        # its own >> 2: whole millimetres
    expect = _truth_mm(scene, 16)
    seen = ~np.isnan(expect)
    np.testing.assert_array_equal(got[seen], np.floor(expect[seen]))
    sensor.stop_ranging()
    assert not bus.chip("left").ranging
