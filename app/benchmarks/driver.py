"""Driver figures: frame decode cost, bytes per frame, firmware upload time on the wire,
and the decode ratio against the PyPI ``vl53l5cx`` port on the same full-output 8x8 frame."""

from __future__ import annotations

import contextlib
import ctypes
import time
from typing import Any
from unittest import mock

from app.benchmarks.framework import BenchOptions, Figures, benchmark, time_call
from drivers import registers as R
from drivers.emulator import EmulatedBus, ManualClock
from drivers.errors import DataError
from drivers.firmware import load_firmware
from drivers.sim.scene import Scene
from drivers.vl53l7cx import VL53L7CX, FrameLayout, frame_layout

UPLOAD_CHUNK_BYTES = 4096
"""The driver's default message size (index included)."""


def upload_bits(image_bytes: int = R.FIRMWARE_SIZE, chunk_bytes: int = UPLOAD_CHUNK_BYTES
                ) -> int:
    """Bits on the wire for the firmware download, as ST's sequence sends it.

    Each I2C message costs a START, the address byte, the 2 index bytes and its payload,
    every byte 8 bits + 1 ACK, then a STOP (START + STOP counted as 2 bit times). The three
    page-select writes (address + 2 index + 1 data byte) are included; the gaps a real
    controller leaves between bytes and messages are not, so this is a lower bound.
    """
    payload = chunk_bytes - 2
    messages = 0
    for _page, _offset, length in R.FIRMWARE_PAGES:
        messages += -(-length // payload)
    page_writes = len(R.FIRMWARE_PAGES) + 1
    bits = 9 * (image_bytes + 3 * messages) + 2 * messages
    bits += page_writes * (9 * 4 + 2)
    return bits


def _ranging_driver(resolution: int, hz: int) -> tuple[VL53L7CX, ManualClock]:
    clock = ManualClock()
    bus = EmulatedBus(Scene.paper_rig(target_xy_mm=(330.0, 330.0)), "left", clock=clock)
    driver = VL53L7CX(bus, firmware=load_firmware(), sleep=clock.advance, monotonic=clock)
    driver.init()
    driver.set_resolution(resolution)
    driver.set_ranging_frequency_hz(hz)
    driver.start_ranging()
    return driver, clock


class _OneFrameBus:
    """A bus that answers every read with the same frame at no cost: decoding only."""

    def __init__(self, frame: bytes) -> None:
        self.frame = frame

    def i2c_rdwr(self, *msgs: Any) -> None:
        for msg in msgs:
            if msg.flags & 1:
                ctypes.memmove(msg.buf, self.frame, msg.len)


def _full_8x8_frame() -> tuple[VL53L7CX, bytes]:
    """ST's full output set at 8x8 with the L5CX 1.x image: what the PyPI port reads."""
    clock = ManualClock()
    bus = EmulatedBus(Scene.paper_rig(target_xy_mm=(330.0, 330.0)), "left", clock=clock)
    driver = VL53L7CX(bus, firmware=load_firmware(use_env=False), outputs=R.ALL_OUTPUTS,
                      sleep=clock.advance, monotonic=clock)
    driver.init()
    driver.set_resolution(64)
    driver.set_ranging_frequency_hz(15)
    driver.start_ranging()
    clock.advance(0.1)
    driver.wait_for_frame()
    assert driver._layout is not None
    return driver, driver._read(0x0000, driver._layout.size)


def peer_comparison(repeats: int) -> Figures:
    """Ours and PyPI ``vl53l5cx`` on one frame, side by side in this process.

    Both read the frame from a bus that hands it over at no cost, so the figures are the
    Python each driver spends per frame: ours in ``decode`` alone and in
    ``get_ranging_data`` (i2c_msg set-up included), the peer in its ``get_ranging_data``
    (its only way in). The ratio is the peer's time over ours.
    """
    driver, raw = _full_8x8_frame()
    layout = driver._layout
    assert layout is not None
    out: Figures = {"frame_bytes": len(raw), "outputs": "all (ST default), 8x8, ULD 1.x"}

    def ours_decode() -> None:
        driver.decode(raw, layout)

    ours_get = VL53L7CX(_OneFrameBus(raw), firmware=driver.firmware, outputs=R.ALL_OUTPUTS)
    ours_get._layout = layout

    def ours_read_and_decode() -> None:
        ours_get._last_stream = None        # the same frame each time is not a duplicate
        ours_get.get_ranging_data()

    out["ours_decode"] = time_call(ours_decode, repeats=repeats)
    out["ours_get_ranging_data"] = time_call(ours_read_and_decode, repeats=repeats)
    try:
        from vl53l5cx.vl53l5cx import VL53L5CX as Peer
    except ImportError:
        out["peer"] = "PyPI vl53l5cx not installed (pip install 'tof-tracker[bench]')"
        return out
    with mock.patch("smbus2.SMBus", lambda bus_id: _OneFrameBus(raw)):
        peer = Peer()                     # it opens smbus2.SMBus(bus_id) itself
    peer.data_read_size = len(raw)
    got = peer.get_ranging_data()
    mine = driver.decode(raw, layout)
    agree = [float(v) for v in got.distance_mm[:64]] == mine.distance_mm.tolist()
    peer_t = time_call(peer.get_ranging_data, repeats=max(20, repeats // 10), warmup=5)
    out["peer_get_ranging_data"] = peer_t
    out["peer"] = "PyPI vl53l5cx (pure-Python port of ST's L5CX ULD 1.2.0)"
    out["distances_agree"] = agree
    median = "median_us"
    out["decode_ratio"] = round(peer_t[median] / out["ours_decode"][median], 1)
    out["get_ranging_data_ratio"] = round(
        peer_t[median] / out["ours_get_ranging_data"][median], 1)
    return out


@benchmark("driver")
def driver_figures(options: BenchOptions) -> Figures:
    """Decode time per frame, bytes per frame, modelled firmware upload time, emulated boot."""
    repeats = 50 if options.quick else 2000
    out: Figures = {}
    for resolution, hz in ((16, 60), (64, 15)):
        grid = "4x4" if resolution == 16 else "8x8"
        driver, clock = _ranging_driver(resolution, hz)
        clock.advance(1.0 / hz)
        driver.wait_for_frame()
        layout = driver._layout
        assert layout is not None
        raw = driver._read(0x0000, layout.size)
        def decode_once(d: VL53L7CX = driver, r: bytes = raw, lay: FrameLayout = layout
                        ) -> None:
            d.decode(r, lay)

        out[f"decode_{grid}"] = time_call(decode_once, repeats=repeats)

        def frame_through_emulator(d: VL53L7CX = driver, c: ManualClock = clock,
                                   period_s: float = 1.0 / hz) -> None:
            c.advance(period_s)
            d.wait_for_frame()
            with contextlib.suppress(DataError):   # a read a frame landed in: dropped
                d.get_ranging_data()

        out[f"emulated_frame_{grid}"] = time_call(
            frame_through_emulator, repeats=max(20, repeats // 20), warmup=5)
    sizes: Figures = {}
    for footer, image in ((20, "l5cx_1x"), (24, "l7cx")):
        for resolution in (16, 64):
            grid = "4x4" if resolution == 16 else "8x8"
            for name, outputs in (("service", R.SERVICE_OUTPUTS), ("full", R.ALL_OUTPUTS),
                                  ("minimal", ())):
                size = frame_layout("1.x", resolution, outputs, footer).size
                sizes[f"{image}_{grid}_{name}"] = size
    out["bytes_per_frame"] = sizes
    out["vs_pypi_vl53l5cx_full_8x8"] = peer_comparison(repeats)
    bits = upload_bits()
    out["firmware_upload_model"] = {
        "bits_on_wire": bits,
        "seconds_at_100khz": round(bits / 100e3, 3),
        "seconds_at_400khz": round(bits / 400e3, 3),
        "seconds_at_1mhz": round(bits / 1e6, 3),
    }
    start = time.perf_counter()
    cpu = time.process_time()
    clock = ManualClock()
    bus = EmulatedBus(Scene.paper_rig(), "left", clock=clock)
    VL53L7CX(bus, firmware=load_firmware(), sleep=clock.advance, monotonic=clock).init()
    out["emulated_boot"] = {"wall_s": round(time.perf_counter() - start, 3),
                            "cpu_s": round(time.process_time() - cpu, 4),
                            "virtual_s_at_1mhz": round(clock(), 3),
                            "wire_s_at_1mhz": round(bus.busy_s, 3),
                            "transactions": bus.transactions}
    return out
