"""The self-test's steps: find, boot (timed), range at every resolution and rate, check the
zone orientation with the user's hand, and keep a short recording for a bug report.

All I/O is injected (:class:`SelftestIO`, ``make_driver``), so the test runs the whole
thing against the emulator on a virtual clock, the hand steps scripted.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.selftest.orientation import covered_half, verdict
from drivers.emulator_timing import BITS_PER_BYTE
from drivers.errors import DataError, DriverError, DuplicateFrame
from drivers.recording import RecordingHeader, RecordingWriter
from drivers.vl53l7cx import VL53L7CX, RangingResult

MATRIX: tuple[tuple[int, int], ...] = ((16, 15), (16, 30), (16, 60), (64, 5), (64, 10), (64, 15))
"""(zones, Hz) ranged for ``seconds_per_config`` each: every resolution, low to top rate."""
HAND_RESOLUTION, HAND_HZ = 64, 10


@dataclass
class SelftestIO:
    """How the self-test talks to the user and to time (all replaceable in tests)."""

    prompt: Callable[[str], str] = input
    say: Callable[[str], None] = print
    hand: Callable[[str, str | None], None] | None = None
    """Emulator only: put a simulated hand over (sensor, half), or take it away (None)."""
    sleep: Callable[[float], None] = time.sleep
    monotonic: Callable[[], float] = time.monotonic


@dataclass
class SensorReport:
    sensor_id: str
    found: bool = False
    error: str | None = None
    boot_s: float | None = None
    upload_s: float | None = None
    effective_bus_khz: float | None = None
    firmware: str | None = None
    ranging: list[dict[str, Any]] = field(default_factory=list)
    orientation: dict[str, Any] | None = None


def _collect(driver: VL53L7CX, io: SelftestIO, seconds: float) -> tuple[list[RangingResult],
                                                                          dict[str, int]]:
    """Frames for ``seconds``; duplicates, corrupt frames and missed frames counted."""
    counts = {"frames": 0, "missed": 0, "duplicate": 0, "corrupt": 0}
    frames: list[RangingResult] = []
    end = io.monotonic() + seconds
    while io.monotonic() < end:
        driver.wait_for_frame(poll_s=0.002)
        try:
            result = driver.get_ranging_data()
        except DuplicateFrame:
            counts["duplicate"] += 1
            continue
        except DataError:
            counts["corrupt"] += 1
            continue
        counts["frames"] += 1
        counts["missed"] += result.frames_skipped
        frames.append(result)
    return frames, counts


def _configure(driver: VL53L7CX, resolution: int, hz: int) -> None:
    driver.set_resolution(resolution)
    driver.set_ranging_frequency_hz(hz)
    driver.start_ranging()


def _boot(report: SensorReport, driver: VL53L7CX, io: SelftestIO) -> None:
    """Time the init and, inside it, the firmware upload (bytes per second over the chunks
    after the first), which gives the effective bus speed: 9 bit times a payload byte."""
    marks: list[tuple[float, int]] = []
    start = io.monotonic()
    driver.init(progress=lambda done, total: marks.append((io.monotonic(), done)))
    report.boot_s = round(io.monotonic() - start, 3)
    if len(marks) > 1 and marks[-1][0] > marks[0][0]:
        rate = (marks[-1][1] - marks[0][1]) / (marks[-1][0] - marks[0][0])   # bytes/s
        report.upload_s = round(marks[-1][1] / rate, 3)
        report.effective_bus_khz = round(rate * BITS_PER_BYTE / 1e3, 1)
    assert driver.firmware is not None
    report.firmware = f"{driver.firmware.name} (ULD {driver.firmware.generation})"


def range_matrix(report: SensorReport, driver: VL53L7CX, io: SelftestIO,
                 seconds: float) -> None:
    for resolution, hz in MATRIX:
        _configure(driver, resolution, hz)
        _frames, counts = _collect(driver, io, seconds)
        driver.stop_ranging()
        expected = int(seconds * hz)
        # a torn read now and then is a late host, not a broken sensor: up to 5 %
        ok = (counts["corrupt"] <= max(1, expected // 20)
              and counts["frames"] + counts["missed"] >= expected - 2)
        report.ranging.append({"zones": resolution, "hz": hz, "seconds": seconds,
                               "expected": expected, **counts,
                               "bytes_per_frame": driver.bytes_per_frame, "ok": ok})


def hand_check(report: SensorReport, driver: VL53L7CX, io: SelftestIO) -> None:
    """"Cover the top half", then "the left half": which zones went near says the mounting."""
    _configure(driver, HAND_RESOLUTION, HAND_HZ)
    seen: dict[str, Any] = {}
    for half in ("top", "left"):
        if io.hand is not None:
            io.hand(report.sensor_id, half)
        io.prompt(f"Cover the {half.upper()} half of sensor {report.sensor_id} with your "
                  "hand, 10-30 cm in front of it (seen from behind the sensor, looking out), "
                  "then press Enter")
        frames, _ = _collect(driver, io, 0.5)
        if frames:
            distance = np.median([f.distance_mm for f in frames], axis=0)
            status = frames[-1].target_status
            seen[half] = covered_half(distance, status, HAND_RESOLUTION)
        if io.hand is not None:
            io.hand(report.sensor_id, None)
    driver.stop_ranging()
    top = seen.get("top")
    left = seen.get("left")
    ok, text = verdict(top.half if top else None, left.half if left else None)
    report.orientation = {"ok": ok, "mounting": text,
                          "top_step": dataclasses.asdict(top) if top else None,
                          "left_step": dataclasses.asdict(left) if left else None}
    io.say(f"  {report.sensor_id}: zone orientation {text}")


def record_short(drivers: dict[str, VL53L7CX], settings: Any, io: SelftestIO,
                 path: Path, seconds: float) -> int:
    """Both sensors at the configured resolution and rate, round robin, into ``path``."""
    for driver in drivers.values():
        _configure(driver, settings.resolution, settings.ranging_hz)
    rig = settings.rig()
    header = RecordingHeader.from_rig(rig, settings.ranging_hz, {"source": "selftest"})
    written = 0
    start = io.monotonic()
    with RecordingWriter(path, header) as writer:
        while io.monotonic() - start < seconds:
            for sid, driver in drivers.items():
                if not driver.check_data_ready():
                    continue
                try:
                    result = driver.get_ranging_data()
                except (DuplicateFrame, DataError):
                    continue
                writer.frame(result.to_zone_frame(sid, io.monotonic() - start))
                written += 1
            io.sleep(0.002)
    for driver in drivers.values():
        driver.stop_ranging()
    return written


def run_selftest(settings: Any, make_driver: Callable[[Any], VL53L7CX], io: SelftestIO,
                 out_dir: Path, *, hand_steps: bool = True, seconds_per_config: float = 1.0,
                 record_s: float = 3.0) -> dict[str, Any]:
    """Every step for every configured sensor; returns the report (also written)."""
    started = io.monotonic()
    reports: dict[str, SensorReport] = {}
    drivers: dict[str, VL53L7CX] = {}
    for cfg in settings.sensors:
        report = reports[cfg.id] = SensorReport(cfg.id)
        io.say(f"sensor {cfg.id}: bus {cfg.bus} address 0x{cfg.address:02x}")
        try:
            driver = make_driver(cfg)
            driver.check_device()
            report.found = True
            _boot(report, driver, io)
            io.say(f"  booted in {report.boot_s} s; firmware upload {report.upload_s} s, "
                   f"effective bus speed {report.effective_bus_khz} kHz")
            range_matrix(report, driver, io, seconds_per_config)
            for row in report.ranging:
                io.say(f"  {row['zones']} zones at {row['hz']} Hz: {row['frames']} frames, "
                       f"{row['missed']} missed, {row['duplicate']} duplicate, "
                       f"{row['corrupt']} corrupt" + ("" if row["ok"] else "  <-- PROBLEM"))
            drivers[cfg.id] = driver
        except DriverError as exc:
            report.error = str(exc)
            io.say(f"  FAILED: {exc}")
    if hand_steps:
        for sid, driver in drivers.items():
            try:
                hand_check(reports[sid], driver, io)
            except DriverError as exc:
                reports[sid].error = str(exc)
    out_dir.mkdir(parents=True, exist_ok=True)
    frames = 0
    if drivers:
        frames = record_short(drivers, settings, io, out_dir / "recording.jsonl", record_s)
    passed = all(r.found and r.error is None and all(x["ok"] for x in r.ranging)
                 and (r.orientation is None or r.orientation["ok"]) for r in reports.values())
    result = {"passed": passed, "seconds": round(io.monotonic() - started, 1),
              "recording": "recording.jsonl" if drivers else None,
              "recording_frames": frames,
              "sensors": {sid: dataclasses.asdict(r) for sid, r in reports.items()}}
    return result
