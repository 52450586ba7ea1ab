"""Frame sources: where one sensor's frames come from (a chip through the driver, or a replay).

Every method here blocks (I2C transfers, sleeps, file reads), so the acquisition loop calls
them only from a worker thread. A source raises on any fault; the loop counts the error,
backs off and calls :meth:`FrameSource.open` again, which re-initialises from scratch.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol

from app.config import Settings
from app.service.bus_pool import BusPool
from drivers.buses import open_bus as open_i2c_bus
from drivers.errors import DataError, DuplicateFrame, FirmwareError
from tracking.frames import ZoneFrame

log = logging.getLogger(__name__)

POLL_INTERVAL_S = 0.002
"""How often a chip source polls data-ready once a frame is due."""
POLL_LEAD_S = 0.003
"""Polling starts this long before the next frame is due (a period after the last one)."""
MAX_BAD_FRAMES_IN_A_ROW = 5
"""Corrupt frames are dropped and counted; this many in a row is a fault (re-init)."""


class SourceFatal(Exception):
    """A fault no retry can fix (e.g. no firmware): the sensor goes to ``failed`` at once."""


class ReplayFinished(Exception):
    """The recording has no more frames for this sensor (and ``--loop`` is off)."""


class FrameSource(Protocol):
    """One sensor's frames. All methods block; call them from a worker thread."""

    sensor_id: str
    bytes_per_frame: int | None

    def open(self, resolution: int, ranging_hz: int) -> None:
        """(Re-)initialise and start producing frames at this zone count and rate."""

    def read(self) -> ZoneFrame:
        """The next frame, stamped with ``time.monotonic()``; raises on any fault."""

    def close(self) -> None:
        """Stop producing frames (stop ranging); safe to call twice or after a fault."""


class ChipSource:
    """A VL53L7CX behind the driver: real ``smbus2.SMBus`` or the emulator's ``EmulatedBus``.

    ``make_driver`` builds a fresh driver object so a re-init after a fault starts from
    nothing cached; it may raise (firmware missing), which counts as a fault.
    """

    def __init__(self, sensor_id: str, make_driver: Callable[[], Any], *,
                 integration_time_ms: int | None = None, target_order: str | None = None,
                 monotonic: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 upload_progress: Callable[[int, int], None] | None = None,
                 warning: str | None = None) -> None:
        self.sensor_id = sensor_id
        self._upload_progress = upload_progress
        """``(bytes_done, bytes_total)`` during each firmware upload (``record``'s bar)."""
        self.bytes_per_frame: int | None = None
        self.warning = warning
        """A standing problem to report in health (e.g. the L5CX image on an L7CX)."""
        self._make_driver = make_driver
        self._integration_time_ms = integration_time_ms
        self._target_order = target_order
        self._monotonic = monotonic
        self._sleep = sleep
        self._driver: Any = None
        self._ranging_hz = 15
        self._seq = 0
        self._completed_s: float | None = None
        """No later than when the chip completed the frame read last (None: unknown)."""
        self._lock = threading.Lock()
        self.frames_duplicate = 0
        """Frames the chip still held from the last read (dropped)."""
        self.frames_corrupt = 0
        """Frames that failed the driver's checks (dropped, no re-init)."""
        self.bus_retries = 0
        """Reads and firmware chunks the driver repeated after a NACK or bus timeout."""
        self._stats_base = (0, 0, 0)

    def open(self, resolution: int, ranging_hz: int) -> None:
        with self._lock:
            self._close_quietly()
            driver = self._make_driver()
            try:
                if self._upload_progress is None:
                    driver.init()
                else:
                    driver.init(progress=self._upload_progress)
                driver.set_resolution(resolution)
                driver.set_ranging_frequency_hz(ranging_hz)
                if self._integration_time_ms is not None and hasattr(
                        driver, "set_integration_time_ms"):
                    driver.set_integration_time_ms(self._integration_time_ms)
                driver.start_ranging()
            except FirmwareError as exc:  # the image itself is wrong: no retry fixes that
                raise SourceFatal(str(exc)) from exc
            self._driver = driver
            self._stats_base = (0, 0, 0)
            self._count()
            self._ranging_hz = ranging_hz
            self._completed_s = None
            self.bytes_per_frame = getattr(driver, "bytes_per_frame", None)

    def read(self) -> ZoneFrame:
        """The next frame; duplicates and corrupt frames are dropped and counted."""
        bad = 0
        while True:
            try:
                return self._read_one()
            except DuplicateFrame:
                pass
            except DataError:
                bad += 1
                if bad >= MAX_BAD_FRAMES_IN_A_ROW:
                    raise
                log.debug("sensor %s: dropped a corrupt frame", self.sensor_id)
            finally:
                self._count()

    def _count(self) -> None:
        """Carry the driver's counters (a fresh driver after each re-init) into ours."""
        stats = getattr(self._driver, "stats", None)
        if stats is None:
            return
        now = (stats.duplicates, stats.corrupt, stats.retries)
        base, self._stats_base = self._stats_base, now
        self.frames_duplicate += now[0] - base[0]
        self.frames_corrupt += now[1] - base[1]
        self.bus_retries += now[2] - base[2]

    def _read_one(self) -> ZoneFrame:
        driver = self._driver
        if driver is None:
            raise RuntimeError(f"sensor {self.sensor_id}: read before open")
        # Three frame periods (at least half a second) without data-ready is a stuck chip.
        now_s = self._monotonic()
        deadline = now_s + max(3.0 / self._ranging_hz, 0.5)
        self._sleep_until_due(now_s)
        not_ready_s: float | None = None
        while True:
            polled_s = self._monotonic()
            if driver.check_data_ready():
                break
            not_ready_s = polled_s
            if polled_s > deadline:
                raise TimeoutError(f"sensor {self.sensor_id}: no frame for "
                                   f"{max(3.0 / self._ranging_hz, 0.5):.2f} s (data-ready "
                                   "never set)")
            self._sleep(POLL_INTERVAL_S)
        self._completed_s = self._completion_bound(not_ready_s, polled_s)
        data = driver.get_ranging_data()
        self._seq += 1
        frame: ZoneFrame = data.to_zone_frame(self.sensor_id, self._monotonic())
        return frame

    def _sleep_until_due(self, now_s: float) -> None:
        """Skip the status reads that cannot succeed: the chip's frames come a period apart.

        On a real bus this cuts the reads per frame from period/poll to about three, and in
        a busy process each one saved is a GIL hand-over saved.
        """
        if self._completed_s is None:
            return
        wait_s = self._completed_s + 1.0 / self._ranging_hz - POLL_LEAD_S - now_s
        if wait_s > 0:
            self._sleep(wait_s)

    def _completion_bound(self, not_ready_s: float | None, ready_s: float) -> float | None:
        """A time no later than the chip completed this frame, so waking never oversleeps.

        A status read that found no frame bounds the completion from below. When the first
        read found one, the completion is at most ``ready_s`` (which may be late by any
        thread delay) and at least a period after the previous frame's (if the chip is not
        faster than set): the smaller is safe, and a chip running fast only makes the next
        wake-up early, where a read that finds no frame re-anchors the bound.
        """
        if not_ready_s is not None:
            return not_ready_s
        if self._completed_s is None:
            return None
        return min(self._completed_s + 1.0 / self._ranging_hz, ready_s)

    def close(self) -> None:
        with self._lock:
            self._close_quietly()

    def _close_quietly(self) -> None:
        driver, self._driver = self._driver, None
        if driver is None:
            return
        try:
            driver.stop_ranging()
        except Exception as exc:  # a dead chip cannot stop; re-init handles it
            log.debug("sensor %s: stop_ranging failed: %s", self.sensor_id, exc)


@dataclasses.dataclass(frozen=True)
class _Lap:
    """Where replay time starts and how long one pass over the recording lasts."""

    t0_s: float
    period_s: float


class ReplayTimeline:
    """Shared pacing of one recording for all its sensors: t_rec -> wall time.

    Frame at recording time ``t`` on lap ``n`` plays at
    ``start + (t - t0 + n * period) / speed`` on the monotonic clock, so the sensors stay in
    step even though each reads the file on its own. :meth:`seek` and :meth:`set_speed`
    (the replay controls, from the event loop) move ``start`` under a lock and wake the
    reading threads; a seek also makes each sensor's reader start again at the new place.
    """

    def __init__(self, path: Path, speed: float = 1.0, loop: bool = False,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        from drivers.recording import open_recording

        if speed <= 0:
            raise ValueError(f"speed = {speed}: must be > 0")
        self.path = path
        self.speed = speed
        self.loop = loop
        self._monotonic = monotonic
        self._open = open_recording
        rec = open_recording(path)
        self.header = rec.header
        t_first: float | None = None
        t_last = 0.0
        counts: dict[str, int] = {}
        for item in rec:
            if isinstance(item, ZoneFrame):
                t_first = item.t_s if t_first is None else t_first
                t_last = item.t_s
                counts[item.sensor_id] = counts.get(item.sensor_id, 0) + 1
        _close(rec)
        if t_first is None:
            raise ValueError(f"{path}: the recording holds no frames")
        self.frame_counts = counts
        self.lap = _Lap(t0_s=t_first,
                        period_s=t_last - t_first + 1.0 / max(1, int(self.header.ranging_hz)))
        self._cond = threading.Condition()
        self.start_s = monotonic()
        self._started = False
        self._last: tuple[float, int] = (t_first, 0)
        self._seek_gen = 0
        self._seek_t_s = t_first
        self.ended: set[str] = set()
        """Sensors whose frames ran out (no ``--loop``); a seek plays them again."""

    @property
    def duration_s(self) -> float:
        """One pass over the recording, in recording seconds."""
        return self.lap.period_s

    @property
    def position_s(self) -> float:
        """Recording seconds (since its first frame) of the newest frame played."""
        with self._cond:
            return self._last[0] - self.lap.t0_s

    def start(self) -> None:
        """The replay's clock starts with the first sensor that opens (not at loading)."""
        with self._cond:
            if not self._started:
                self._started = True
                self.start_s = self._monotonic() - self._offset_s(*self._last)

    def frames(self, sensor_id: str) -> Iterator[ZoneFrame]:
        """This sensor's frames in file order, forever when looping; a seek restarts it."""
        self.start()
        while True:
            with self._cond:
                gen, skip_to_s = self._seek_gen, self._seek_t_s
            lap = 0
            restart = False
            while not restart:
                rec = self._open(self.path)
                try:
                    for item in rec:
                        if not isinstance(item, ZoneFrame) or item.sensor_id != sensor_id:
                            continue
                        if lap == 0 and item.t_s < skip_to_s:
                            continue
                        frame = self._restamp(item, lap, gen)
                        if frame is None:  # a seek: start again from its place
                            restart = True
                            break
                        yield frame
                finally:
                    _close(rec)
                if restart:
                    break
                if not self.loop:
                    with self._cond:
                        if gen == self._seek_gen:
                            self.ended.add(sensor_id)
                            return
                    break  # a seek came as the file ended: play from its place
                lap += 1
                skip_to_s = -float("inf")

    def _offset_s(self, t_rec_s: float, lap: int) -> float:
        return (t_rec_s - self.lap.t0_s + lap * self.lap.period_s) / self.speed

    def rebase(self) -> None:
        """After a pause: the next frame plays now instead of rushing to catch up."""
        with self._cond:
            self.start_s = self._monotonic() - self._offset_s(*self._last)
            self._cond.notify_all()

    def set_speed(self, speed: float) -> None:
        """Play faster or slower from here on, without a jump in the recording's time."""
        if not speed > 0:
            raise ValueError(f"speed = {speed}: must be > 0")
        with self._cond:
            now = self._monotonic()
            played_s = (now - self.start_s) * self.speed
            self.speed = float(speed)
            self.start_s = now - played_s / self.speed
            self._cond.notify_all()

    def seek(self, position_s: float) -> None:
        """Play from ``position_s`` recording seconds (0 to ``duration_s``) on, now."""
        if not 0 <= position_s <= self.duration_s:
            raise ValueError(f"position_s = {position_s}: must be within 0-"
                             f"{self.duration_s:.3f} s")
        with self._cond:
            target_s = self.lap.t0_s + position_s
            self.ended.clear()
            self._seek_gen += 1
            self._seek_t_s = target_s
            self._last = (target_s, 0)
            self.start_s = self._monotonic() - self._offset_s(target_s, 0)
            self._cond.notify_all()

    def _restamp(self, frame: ZoneFrame, lap: int, gen: int) -> ZoneFrame | None:
        """Wait until the frame is due and stamp it; None when a seek came meanwhile."""
        with self._cond:
            while True:
                if gen != self._seek_gen:
                    return None
                wait_s = self.start_s + self._offset_s(frame.t_s, lap) - self._monotonic()
                if wait_s <= 0:
                    break
                self._cond.wait(wait_s)
            self._last = (frame.t_s, lap)
        return dataclasses.replace(frame, t_s=self._monotonic())


def _close(rec: object) -> None:
    closer = getattr(rec, "close", None)
    if callable(closer):
        closer()


class ReplaySource:
    """One sensor's frames from a recording, paced by its timestamps times ``speed``."""

    def __init__(self, sensor_id: str, timeline: ReplayTimeline) -> None:
        self.sensor_id = sensor_id
        self.bytes_per_frame: int | None = None
        self.timeline = timeline
        """Shared by every sensor of the replay; the replay controls act on it."""
        self._frames: Iterator[ZoneFrame] | None = None

    def open(self, resolution: int, ranging_hz: int) -> None:
        if self._frames is None:
            self._frames = self.timeline.frames(self.sensor_id)
        else:  # resumed after a pause: carry on from here, at the recording's pace
            self.timeline.rebase()

    def read(self) -> ZoneFrame:
        if self._frames is None:
            raise RuntimeError(f"sensor {self.sensor_id}: read before open")
        try:
            return next(self._frames)
        except StopIteration:
            self._frames = None  # opened again (after a seek), it plays from the seek
            raise ReplayFinished(f"sensor {self.sensor_id}: end of recording") from None

    def close(self) -> None:
        """Keeps the position in the file: pause/resume continues where it stopped."""


def open_gpiod_lpn(cfg: Any) -> Any:
    """The sensor's LPn line through libgpiod, driven low until its bring-up."""
    from drivers.buses import GpiodLine

    return GpiodLine(cfg.gpio_chip, int(cfg.lpn_gpio), consumer=f"tof-tracker-{cfg.id}")


def chip_sources(settings: Settings, firmware: Any, *,
                 open_bus: Callable[[int], Any] = open_i2c_bus,
                 open_lpn: Callable[[Any], Any] = open_gpiod_lpn,
                 pool: BusPool | None = None,
                 upload_progress: Callable[[int, int], None] | None = None
                 ) -> dict[str, FrameSource]:
    """Real sensors: one shared bus object per I2C bus, the driver on top.

    Sensors with an ``lpn_gpio`` are moved to their configured address at every
    (re-)initialisation that finds them elsewhere (see :mod:`app.service.bus_pool`), so one bus can
    carry several sensors and a chip that lost power is re-addressed before its re-init.
    """
    from drivers.vl53l7cx import VL53L7CX

    pool = pool or BusPool(settings.sensors, open_bus, open_lpn)
    sources: dict[str, FrameSource] = {}
    for cfg in settings.sensors:
        def make(cfg: Any = cfg) -> Any:
            bus = pool.bus(cfg.bus)
            pool.ensure_address(cfg, lambda b, a: VL53L7CX(b, a, bus_label=str(cfg.bus),
                                                           firmware=firmware))
            return VL53L7CX(bus, cfg.address, bus_label=str(cfg.bus), firmware=firmware)

        sources[cfg.id] = ChipSource(cfg.id, make,
                                     integration_time_ms=settings.integration_time_ms,
                                     upload_progress=upload_progress,
                                     warning=getattr(firmware, "warning", None))
    return sources


SIM_STATIC_TARGET_MM = (470.0, 500.0)
"""Where the sim's target stands when the demo scenario is unavailable."""
SIM_DEMO_SCENARIO = "demo"
"""What ``serve --sim`` shows: a target walked around the frame, with an empty stretch."""


def sim_scene(settings: Settings) -> tuple[Any, float | None]:
    """The shared simulated scene: the looping demo scenario, else a static target.

    Returns the scene and the scenario's duration (None for a static scene).
    """
    from drivers.sim.scenarios import make_scenario
    from drivers.sim.scene import Scene

    try:
        scen = make_scenario(SIM_DEMO_SCENARIO, resolution=settings.resolution,
                             ranging_hz=settings.ranging_hz, physics=settings.sim_physics)
        return scen.scene, float(scen.duration_s)
    except (KeyError, ValueError, AttributeError) as exc:
        log.warning("sim: no %r scenario (%s); using a static target at %s",
                    SIM_DEMO_SCENARIO, exc, SIM_STATIC_TARGET_MM)
        return Scene.paper_rig(target_xy_mm=SIM_STATIC_TARGET_MM,
                               physics=settings.sim_physics), None


@dataclasses.dataclass
class SimRig:
    """The simulated rig: one scene, one emulated bus per sensor, a chip source on each."""

    scene: Any
    buses: dict[str, Any]
    sources: dict[str, FrameSource]
    renderer: Any = None
    """The :class:`drivers.sim.process.SceneProcess` rendering the scene, if any."""

    def close(self) -> None:
        """Stop the rendering process (if there is one)."""
        if self.renderer is not None:
            self.renderer.close()


def sim_rig(settings: Settings, firmware: Any, scene: Any = None,
            duration_s: float | None = None, *, render_process: bool = False) -> SimRig:
    """The simulated rig through the real driver: one ``EmulatedBus`` per sensor, one scene.

    The paper's rig has one sensor per bus, so each sensor gets its own emulated bus; the
    scene's clock loops over the demo scenario so the target keeps walking. With
    ``render_process`` the scene is rendered in a child process (``serve --sim``: the
    service process then does what it does on a Pi); call ``close()`` when done.
    """
    from drivers.emulator import EmulatedBus
    from drivers.vl53l7cx import VL53L7CX

    if scene is None:
        scene, duration_s = sim_scene(settings)
    renderer = None
    if render_process:
        from drivers.sim.process import SceneProcess

        renderer = SceneProcess(scene)
    clock = _looping_clock(duration_s)
    buses: dict[str, Any] = {}
    sources: dict[str, FrameSource] = {}
    for cfg in settings.sensors:
        bus = EmulatedBus(renderer or scene, sensor_id=cfg.id, scene_clock=clock,
                          bus_label=f"sim-{cfg.id}")
        buses[cfg.id] = bus

        def make(cfg: Any = cfg, bus: Any = bus) -> Any:
            return VL53L7CX(bus, 0x29, bus_label=f"sim-{cfg.id}", firmware=firmware)

        sources[cfg.id] = ChipSource(cfg.id, make,
                                     integration_time_ms=settings.integration_time_ms,
                                     warning=getattr(firmware, "warning", None))
    return SimRig(scene, buses, sources, renderer)


def sim_sources(settings: Settings, firmware: Any) -> dict[str, FrameSource]:
    """The simulated rig's sources (see :func:`sim_rig`)."""
    return sim_rig(settings, firmware).sources


def _looping_clock(duration_s: float | None) -> Callable[[], float]:
    start = time.monotonic()
    if not duration_s:
        return lambda: time.monotonic() - start
    return lambda: (time.monotonic() - start) % duration_s
