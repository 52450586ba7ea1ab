"""Driver figures: frame decode cost, bytes per frame, firmware upload time on the wire."""

from __future__ import annotations

import time

from app.benchmarks.framework import BenchOptions, Figures, benchmark, time_call
from drivers import registers as R
from drivers.emulator import EmulatedBus, ManualClock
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
    bits = upload_bits()
    out["firmware_upload_model"] = {
        "bits_on_wire": bits,
        "seconds_at_100khz": round(bits / 100e3, 3),
        "seconds_at_400khz": round(bits / 400e3, 3),
        "seconds_at_1mhz": round(bits / 1e6, 3),
    }
    start = time.perf_counter()
    cpu = time.process_time()
    bus = EmulatedBus(Scene.paper_rig(), "left")
    VL53L7CX(bus, firmware=load_firmware()).init()
    out["emulated_boot"] = {"wall_s": round(time.perf_counter() - start, 3),
                            "cpu_s": round(time.process_time() - cpu, 4),
                            "transactions": bus.transactions}
    return out
