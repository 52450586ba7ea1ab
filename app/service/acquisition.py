"""The acquisition loop: one task per sensor, frames paired by time, one snapshot per pair.

Every blocking call (I2C, sleeps, file reads) runs on the sensor's own single-thread
executor, so a hung bus stalls that sensor only: the event loop, the other sensor and
every client keep going. While a sensor streams, its thread runs the read loop itself
(wait for data-ready, read, decode, stamp) and hands each frame to the event loop through
a :class:`FrameHandoff` that never blocks the thread: a loop busy fanning out to many
clients delays the processing of a frame, but the next read starts on time, so the chip
(which keeps only its newest frame) never overwrites one unread.

Faults move a sensor through ``retrying`` (exponential backoff, full re-init) to
``failed`` (still retried at the longest interval, so a chip that comes back is picked
up); the position is then computed from the sensors that remain and marked degraded, and
stale frames never make a position.
"""

from __future__ import annotations

import asyncio
import collections
import dataclasses
import logging
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from app.config import Settings
from app.service.hub import Hub
from app.service.metrics import Metrics
from app.service.snapshot import Mode, SensorHealth, SensorState, Snapshot
from app.service.sources import FrameSource, ReplayFinished, SourceFatal
from tracking.frames import ZoneFrame
from tracking.geometry import Rig
from tracking.result import TrackResult
from tracking.zones import ZoneState

log = logging.getLogger(__name__)

TRAIL_LENGTH = 60
"""Valid positions kept for the dashboard's fading trail (4 s at 15 Hz)."""
HEARTBEAT_S = 1.0
"""A snapshot goes out at least this often, so health shows up even with no frames."""
HANDOFF_FRAMES = 64
"""Frames a sensor's thread may queue for a busy event loop (about 1 s at 60 Hz)."""
GIL_SWITCH_INTERVAL_S = 0.001
"""Every I2C transfer and poll sleep releases the GIL; with CPython's default 5 ms switch
interval a busy event loop makes each re-acquire wait up to 5 ms, and the four or so per
frame then add up to more than a 60 Hz frame period. At 1 ms the reading threads get the
GIL back promptly (the service lowers the interval, never raises it)."""


@dataclass(frozen=True)
class Backoff:
    """Retry policy: ``initial_s`` doubling to ``max_s``; ``failed`` after ``fail_after``."""

    initial_s: float = 0.5
    max_s: float = 30.0
    fail_after: int = 6
    open_timeout_s: float = 60.0
    read_timeout_s: float = 5.0

    def delay_s(self, failures: int) -> float:
        """Wait before attempt ``failures + 1``: 0.5, 1, 2, 4, ... capped at ``max_s``."""
        return float(min(self.initial_s * 2.0 ** max(0, failures - 1), self.max_s))


@dataclass
class SensorRunner:
    """Mutable per-sensor state, touched only from the event loop."""

    source: FrameSource
    state: SensorState = "starting"
    frames: int = 0
    frames_missed: int = 0
    """Chip frames overwritten before they were read (gaps in the driver's frame count)."""
    errors: int = 0
    reinits: int = 0
    failures: int = 0
    latest: ZoneFrame | None = None
    latest_at_s: float | None = None
    last_error: str | None = None
    retry_at_s: float | None = None
    rate_hz: float = 0.0
    used_seq: int = -1
    last_read_s: float | None = None
    last_seq: int | None = None
    """The driver's count of the last frame read; None at the start of each stream."""
    executor: ThreadPoolExecutor = field(init=False)
    signal: asyncio.Event = field(init=False)
    """Set by the handoff (frames), the reading thread's end, pause and config changes."""

    def __post_init__(self) -> None:
        self.executor = self._new_executor()
        self.signal = asyncio.Event()

    def _new_executor(self) -> ThreadPoolExecutor:
        return ThreadPoolExecutor(max_workers=1,
                                  thread_name_prefix=f"sensor-{self.source.sensor_id}")

    def replace_executor(self) -> None:
        """Abandon a thread stuck in a hung call; the next call gets a fresh one."""
        self.executor.shutdown(wait=False, cancel_futures=True)
        self.executor = self._new_executor()


class FrameHandoff:
    """Frames from a sensor's reading thread to the event loop; ``put`` never blocks.

    The thread appends a frame and, only when none was already pending, schedules one
    wake-up with ``loop.call_soon_threadsafe``; the loop takes everything pending, in order.
    If the loop falls more than ``max_frames`` behind, the oldest pending frames are
    coalesced away (counted, still read from the chip: tracking only ever wants the newest).
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, notify: Callable[[], None],
                 max_frames: int = HANDOFF_FRAMES) -> None:
        self._loop = loop
        self._notify = notify
        self._max_frames = max_frames
        self._lock = threading.Lock()
        self._frames: collections.deque[ZoneFrame] = collections.deque()
        self._coalesced = 0
        self._scheduled = False
        self._closed = False
        self.last_put_s = time.monotonic()
        """When the thread last made progress (monotonic): the hung-bus watchdog's clock."""

    def put(self, frame: ZoneFrame) -> bool:
        """Queue a frame (reading thread); False once the loop no longer wants frames."""
        with self._lock:
            if self._closed:
                return False
            if len(self._frames) >= self._max_frames:
                self._frames.popleft()
                self._coalesced += 1
            self._frames.append(frame)
            self.last_put_s = time.monotonic()
            if self._scheduled:
                return True
            self._scheduled = True
        try:
            self._loop.call_soon_threadsafe(self._notify)
        except RuntimeError:  # the loop is closed: the service is going away
            return False
        return True

    def take(self) -> tuple[list[ZoneFrame], int]:
        """Everything pending, oldest first, and how many were coalesced away (loop)."""
        with self._lock:
            frames = list(self._frames)
            self._frames.clear()
            coalesced, self._coalesced = self._coalesced, 0
            self._scheduled = False
        return frames, coalesced

    def close(self) -> None:
        """Refuse further frames: the thread stops at its next ``put``."""
        with self._lock:
            self._closed = True
            self._frames.clear()


def read_frames(source: FrameSource, handoff: FrameHandoff, stop: threading.Event) -> None:
    """A sensor's worker thread while streaming: read frame after frame, hand each over.

    Returns when ``stop`` is set or the handoff is closed; a fault raises (to the loop).
    """
    while not stop.is_set():
        if not handoff.put(source.read()):
            return


def _reader_done(fut: asyncio.Future[None], signal: asyncio.Event) -> None:
    """Wake the sensor task; a fault raised after it stopped listening is only logged."""
    signal.set()
    if not fut.cancelled() and fut.exception() is not None:
        log.debug("reading thread ended: %s", fut.exception())


class Acquisition:
    """Owns the sensor tasks, the tracking pipeline and what gets published to the hub."""

    def __init__(self, settings: Settings, rig: Rig, sources: dict[str, FrameSource], *,
                 mode: Mode, hub: Hub, metrics: Metrics,
                 pipeline_factory: Callable[[Rig, str, Any], Any],
                 background: Any = None, backoff: Backoff | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.settings = settings
        self.rig = rig
        self.mode = mode
        self.hub = hub
        self.metrics = metrics
        self.backoff = backoff or Backoff()
        self._clock = clock
        self._pipeline_factory = pipeline_factory
        self.pipeline = pipeline_factory(rig, settings.estimator, background)
        self.runners = {sid: SensorRunner(src) for sid, src in sources.items()}
        for sid in self.runners:  # export the series at 0, so a rate() has a start
            metrics.frames_missed.labels(sid)
        self._pipeline_executor = ThreadPoolExecutor(max_workers=1,
                                                     thread_name_prefix="pipeline")
        self._wake = asyncio.Event()
        self._resume = asyncio.Event()
        self._resume.set()
        self._config_gen = 0
        self._seq = 0
        self._trail: collections.deque[tuple[float, float]] = collections.deque(
            maxlen=TRAIL_LENGTH)
        self.frame_listeners: list[Callable[[ZoneFrame], None]] = []
        self.zone_step: Callable[[TrackResult, float, bool], tuple[ZoneState, ...]] | None = None
        """Evaluates the zones on each published result (result, Unix time, paused)."""
        self._tasks: list[asyncio.Task[None]] = []
        self._stopping = False

    # -- life cycle ---------------------------------------------------------------------

    def start(self) -> None:
        """Start one task per sensor plus the pairing task (call from the running loop)."""
        if sys.getswitchinterval() > GIL_SWITCH_INTERVAL_S:
            sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        for sid, runner in self.runners.items():
            self._tasks.append(asyncio.create_task(self._sensor_loop(runner),
                                                   name=f"sensor-{sid}"))
        self._tasks.append(asyncio.create_task(self._pair_loop(), name="pairing"))

    async def stop(self) -> None:
        """Cancel the tasks, stop ranging, join the worker threads (bounded)."""
        self._stopping = True
        for task in self._tasks:
            task.cancel()
        if self._tasks:
            _, pending = await asyncio.wait(self._tasks, timeout=5.0)
            for task in pending:
                log.error("task %s did not stop within 5 s", task.get_name())
        self._tasks.clear()
        loop = asyncio.get_running_loop()
        closes = [loop.run_in_executor(r.executor, r.source.close)
                  for r in self.runners.values()]
        done, _ = await asyncio.wait([asyncio.ensure_future(c) for c in closes], timeout=2.0)
        for fut in done:
            if fut.exception() is not None:
                log.debug("close failed: %s", fut.exception())
        for runner in self.runners.values():
            runner.executor.shutdown(wait=False, cancel_futures=True)
        self._pipeline_executor.shutdown(wait=False, cancel_futures=True)

    # -- controls (called by app.service.control only) ------------------------------------------

    @property
    def paused(self) -> bool:
        return not self._resume.is_set()

    def pause(self) -> None:
        self._resume.clear()
        self._wake.set()
        self._signal_sensors()

    def resume(self) -> None:
        self._resume.set()
        self._wake.set()
        self._signal_sensors()

    def _signal_sensors(self) -> None:
        """Make streaming sensor tasks look at pause / config now, not at the next frame."""
        for runner in self.runners.values():
            runner.signal.set()

    async def set_estimator(self, name: str) -> None:
        """Switch the estimator between two frames (serialised with ``process``)."""
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(self._pipeline_executor, self.pipeline.set_estimator, name)
        self.settings = self.settings.model_copy(update={"estimator": name})

    async def apply_settings(self, new: Settings, background: Any = None) -> None:
        """Adopt new live settings; re-configures the chips when zones or rate change."""
        old = self.settings
        self.settings = new
        rig_changed = (new.resolution != old.resolution
                       or new.target_radius_mm != old.target_radius_mm)
        if rig_changed:
            for runner in self.runners.values():  # old-resolution frames must not meet the
                runner.latest = None              # new rig in the pipeline
                runner.latest_at_s = None
            self.rig = dataclasses.replace(self.rig, resolution=new.resolution,
                                           target_radius_mm=new.target_radius_mm)
            if new.resolution != old.resolution:
                keep = background  # the stored model for the new zone count, if any
            else:  # keep a captured model; an online-learnt one simply restarts
                keep = None if getattr(self.pipeline, "learn_online", True) else self.background
            self.pipeline = await self._in_pipeline(self._pipeline_factory, self.rig,
                                                    new.estimator, keep)
            self._trail.clear()
        elif new.estimator != old.estimator:
            await self.set_estimator(new.estimator)
        if (new.resolution, new.ranging_hz, new.integration_time_ms) != (
                old.resolution, old.ranging_hz, old.integration_time_ms):
            self._config_gen += 1
            self._wake.set()
            self._signal_sensors()

    def restart_sources(self) -> None:
        """Open every source again, as after a config change (a replay seeked after its end)."""
        self._config_gen += 1
        self._wake.set()
        self._signal_sensors()

    async def reset_track(self) -> None:
        """Forget the track and the trail (the replay jumped to another time)."""
        self._trail.clear()
        reset = getattr(self.pipeline, "reset", None)
        if callable(reset):
            await self._in_pipeline(reset)

    @property
    def background(self) -> Any:
        return getattr(self.pipeline, "background", None)

    def background_pairs(self) -> int:
        """Frame pairs a background capture collects: about a second, at least five."""
        return max(5, self.settings.ranging_hz)

    async def capture_background(self, pairs: int | None = None,
                                 timeout_s: float | None = None,
                                 on_pair: Callable[[int, int], None] | None = None) -> Any:
        """Collect ``pairs`` fresh frame pairs of the empty scene and learn them.

        ``on_pair(n, wanted)`` is called after each pair (a job's progress). The timeout,
        by default 10 s or three times the capture at the current rate, raises
        ``TimeoutError`` when the sensors deliver too few frames.
        """
        collected = await self.collect_pairs(pairs or self.background_pairs(), timeout_s,
                                             on_pair)
        await self._in_pipeline(self.pipeline.capture_background, collected)
        return self.background

    async def collect_pairs(self, wanted: int, timeout_s: float | None = None,
                            on_pair: Callable[[int, int], None] | None = None
                            ) -> list[dict[str, ZoneFrame]]:
        """The next ``wanted`` published frame pairs (each: the sensors that delivered).

        ``on_pair(n, wanted)`` after each; ``TimeoutError`` after ``timeout_s`` (default 10 s
        or three times the collection at the current rate) with too few frames.
        """
        if timeout_s is None:
            timeout_s = max(10.0, 3.0 * wanted / self.settings.ranging_hz)
        collected: list[dict[str, ZoneFrame]] = []
        sub = self.hub.subscribe()
        try:
            async with asyncio.timeout(timeout_s):
                last_seq = -1
                while len(collected) < wanted:
                    snap = await sub.next()
                    frames = {k: v for k, v in snap.frames.items() if v is not None}
                    if snap.seq != last_seq and frames:
                        collected.append(frames)
                        last_seq = snap.seq
                        if on_pair is not None:
                            on_pair(len(collected), wanted)
        finally:
            self.hub.unsubscribe(sub)
        return collected

    @property
    def pipeline_rig(self) -> Rig:
        """The rig the tracking uses: the configured one, corrected by the calibration."""
        rig: Rig = getattr(self.pipeline, "rig", self.rig)
        return rig

    async def rebuild_pipeline(self) -> None:
        """A fresh pipeline from the factory (a calibration was applied or undone); a
        captured background model is kept, the track and the trail start again."""
        keep = None if getattr(self.pipeline, "learn_online", True) else self.background
        self.pipeline = await self._in_pipeline(self._pipeline_factory, self.rig,
                                                self.settings.estimator, keep)
        self._trail.clear()

    # -- health -------------------------------------------------------------------------

    def health(self) -> dict[str, SensorHealth]:
        now = self._clock()
        out = {}
        for sid, r in self.runners.items():
            age = None if r.latest_at_s is None else max(0.0, now - r.latest_at_s)
            retry = None if r.retry_at_s is None else max(0.0, r.retry_at_s - now)
            out[sid] = SensorHealth(sensor_id=sid, state=r.state, frames=r.frames,
                                    frames_missed=r.frames_missed, errors=r.errors,
                                    reinits=r.reinits, last_frame_age_s=age,
                                    last_error=r.last_error, retry_in_s=retry,
                                    bytes_per_frame=r.source.bytes_per_frame,
                                    **_driver_counts(r.source))
        return out

    def max_frame_age_s(self) -> float:
        """Older frames never make a position: 2.5 frame periods, at least 0.2 s."""
        return max(2.5 / self.settings.ranging_hz, 0.2)

    # -- sensor tasks -------------------------------------------------------------------

    async def _call(self, runner: SensorRunner, timeout_s: float, fn: Callable[..., Any],
                    *args: Any) -> Any:
        loop = asyncio.get_running_loop()
        if self._stopping:
            raise asyncio.CancelledError
        fut = loop.run_in_executor(runner.executor, fn, *args)
        deadline = asyncio.timeout(timeout_s)  # unlike 3.11's wait_for, never eats a cancel
        try:
            async with deadline:
                return await fut
        except TimeoutError:
            if not deadline.expired():
                raise  # the call itself timed out (e.g. data-ready never set): its message
            runner.replace_executor()
            raise TimeoutError(f"sensor {runner.source.sensor_id}: {fn.__name__} did not "
                               f"return within {timeout_s:g} s (bus hung?)") from None

    async def _sensor_loop(self, r: SensorRunner) -> None:
        while not self._stopping:
            if self.paused:
                await self._close_quietly(r)
                r.state = "paused"
                self._wake.set()
                await self._resume.wait()
                r.state = "starting" if r.failures == 0 else "retrying"
                continue
            gen = self._config_gen
            try:
                await self._call(r, self.backoff.open_timeout_s, r.source.open,
                                 self.settings.resolution, self.settings.ranging_hz)
                r.reinits += 1
                self.metrics.reinits.labels(r.source.sensor_id).inc()
                await self._stream(r, gen)
                await self._close_quietly(r)
            except asyncio.CancelledError:
                raise
            except (SourceFatal, ReplayFinished) as exc:
                self._mark_failed(r, exc)
                await self._close_quietly(r)
                # Nothing a retry can fix: wait for a change of config (or stop).
                await self._wait_for_config_change(gen)
            except Exception as exc:
                await self._on_fault(r, exc, gen)

    async def _stream(self, r: SensorRunner, gen: int) -> None:
        """Deliver frames until pause or a config change; raises the fault that ends it.

        The worker thread reads on its own (:func:`read_frames`); this task only consumes
        the handoff. A thread that makes no progress for ``read_timeout_s`` (a call that
        never returns: hung bus) is abandoned and the executor gets a fresh thread.
        """
        if self._stopping:
            raise asyncio.CancelledError
        loop = asyncio.get_running_loop()
        r.signal.clear()
        handoff = FrameHandoff(loop, r.signal.set)
        stop = threading.Event()
        r.last_seq = None  # the driver counts afresh after every (re-)start of ranging
        reader = loop.run_in_executor(r.executor, read_frames, r.source, handoff, stop)
        reader.add_done_callback(lambda fut: _reader_done(fut, r.signal))
        timeout_s = self.backoff.read_timeout_s
        try:
            while not self.paused and gen == self._config_gen:
                wait_s = handoff.last_put_s + timeout_s - time.monotonic()
                if wait_s > 0:
                    try:
                        async with asyncio.timeout(wait_s):
                            await r.signal.wait()
                    except TimeoutError:
                        pass
                r.signal.clear()
                frames, coalesced = handoff.take()
                if reader.done():  # a fault: deliver what was read before it, then raise
                    more, more_coalesced = handoff.take()
                    self._on_frames(r, frames + more, coalesced + more_coalesced)
                    reader.result()
                    return
                if frames or coalesced:
                    self._on_frames(r, frames, coalesced)
                elif time.monotonic() - handoff.last_put_s > timeout_s:
                    handoff.close()
                    r.replace_executor()
                    raise TimeoutError(f"sensor {r.source.sensor_id}: read did not return "
                                       f"within {timeout_s:g} s (bus hung?)")
        finally:
            stop.set()  # the thread ends after its current read; close() queues behind it
            handoff.close()

    def _on_frames(self, r: SensorRunner, frames: list[ZoneFrame], coalesced: int) -> None:
        """Count and publish a batch of frames read by the thread (oldest first)."""
        sid = r.source.sensor_id
        if coalesced:
            log.warning("sensor %s: event loop %d frames behind; kept the newest",
                        sid, coalesced)
        frames = [f for f in frames if f.resolution == self.rig.resolution]
        if not frames:
            return  # read just before a change of resolution took effect
        for frame in frames:
            if r.last_read_s is not None:
                dt = frame.t_s - r.last_read_s
                if dt > 0:
                    r.rate_hz = 1.0 / dt if r.rate_hz == 0 else 0.9 * r.rate_hz + 0.1 / dt
            r.last_read_s = frame.t_s
        self._count_missed(r, frames, coalesced)
        r.latest, r.latest_at_s = frames[-1], self._clock()
        r.frames += len(frames) + coalesced
        r.failures = 0
        r.retry_at_s = None
        if r.state != "ok":
            log.info("sensor %s: delivering frames", sid)
        r.state = "ok"
        self.metrics.frames.labels(sid).inc(len(frames) + coalesced)
        self.metrics.frame_rate.labels(sid).set(r.rate_hz)
        self.metrics.sensor_ok.labels(sid).set(1)
        for frame in frames:
            for listener in self.frame_listeners:
                try:
                    listener(frame)
                except Exception:
                    log.exception("frame listener failed")
        self._wake.set()

    def _count_missed(self, r: SensorRunner, frames: list[ZoneFrame], coalesced: int) -> None:
        """Gaps in the driver's frame count are chip frames nobody read (frames coalesced
        away in the handoff were read, so they are not gaps)."""
        gaps = 0
        for frame in frames:
            if r.last_seq is not None and frame.seq > r.last_seq + 1:
                gaps += frame.seq - r.last_seq - 1
            r.last_seq = frame.seq
        missed = max(0, gaps - coalesced)
        if missed:
            r.frames_missed += missed
            self.metrics.frames_missed.labels(r.source.sensor_id).inc(missed)

    def _mark_failed(self, r: SensorRunner, exc: Exception) -> None:
        r.state = "failed"
        r.last_error = str(exc)
        r.retry_at_s = None
        self.metrics.sensor_ok.labels(r.source.sensor_id).set(0)
        log.error("sensor %s: %s", r.source.sensor_id, exc)
        self._wake.set()

    async def _on_fault(self, r: SensorRunner, exc: Exception, gen: int) -> None:
        sid = r.source.sensor_id
        r.errors += 1
        r.failures += 1
        r.last_error = f"{type(exc).__name__}: {exc}"
        delay = self.backoff.delay_s(r.failures)
        r.state = "failed" if r.failures >= self.backoff.fail_after else "retrying"
        r.retry_at_s = self._clock() + delay
        self.metrics.i2c_errors.labels(sid).inc()
        self.metrics.sensor_ok.labels(sid).set(0)
        log.warning("sensor %s: %s; %s, next attempt in %.1f s", sid, r.last_error,
                    r.state, delay, extra={"sensor": sid, "failures": r.failures})
        self._wake.set()
        await self._close_quietly(r)
        await self._sleep_unless_config_change(delay, gen)

    async def _close_quietly(self, r: SensorRunner) -> None:
        try:
            await self._call(r, 2.0, r.source.close)
        except Exception as exc:
            log.debug("sensor %s: close failed: %s", r.source.sensor_id, exc)

    async def _wait_for_config_change(self, gen: int) -> None:
        while gen == self._config_gen:
            await asyncio.sleep(0.2)

    async def _sleep_unless_config_change(self, delay_s: float, gen: int) -> None:
        end = self._clock() + delay_s
        while gen == self._config_gen and self._clock() < end:
            await asyncio.sleep(min(0.1, max(0.0, end - self._clock())))

    # -- pairing and publication --------------------------------------------------------

    def _all_fresh(self) -> bool:
        """True when every delivering sensor has a frame not yet used."""
        live = [r for r in self.runners.values() if r.state == "ok"]
        return bool(live) and all(r.latest is not None and r.latest.seq != r.used_seq
                                  for r in live)

    def _any_fresh(self) -> bool:
        return any(r.latest is not None and r.latest.seq != r.used_seq
                   for r in self.runners.values())

    async def _pair_loop(self) -> None:
        while True:
            try:
                await self._pair_once()
            except asyncio.CancelledError:
                raise
            except Exception:  # never let one bad pass end publication
                log.exception("pairing failed; continuing")
                await asyncio.sleep(0.1)

    async def _pair_once(self) -> None:
        """One publication: wait for a frame (or the heartbeat), pair, publish."""
        try:
            await asyncio.wait_for(self._wake.wait(), HEARTBEAT_S)
        except TimeoutError:
            await self._publish()
            return
        self._wake.clear()
        if self._any_fresh() and not self._all_fresh():
            # Hold for the other sensor's frame, at most half a frame period.
            hold_until = self._clock() + 0.5 / self.settings.ranging_hz
            while not self._all_fresh() and self._clock() < hold_until:
                try:
                    await asyncio.wait_for(self._wake.wait(),
                                           max(0.0, hold_until - self._clock()))
                except TimeoutError:
                    break
                self._wake.clear()
        await self._publish()

    async def _in_pipeline(self, fn: Callable[..., Any], *args: Any) -> Any:
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self._pipeline_executor, fn, *args)

    async def _publish(self) -> None:
        now = self._clock()
        max_age = self.max_frame_age_s()
        frames: dict[str, ZoneFrame | None] = {}
        fresh = False
        for sid, r in self.runners.items():
            # only a sensor that is delivering right now contributes: a frame read just
            # before a fault is not evidence of where the target is after it
            usable = (r.state == "ok" and r.latest is not None and r.latest_at_s is not None
                      and now - r.latest_at_s <= max_age and not self.paused)
            frames[sid] = r.latest if usable else None
            if usable and r.latest is not None and r.latest.seq != r.used_seq:
                fresh = True
                r.used_seq = r.latest.seq
        prev = self.hub.latest
        if not fresh and prev is not None and not self.paused and any(frames.values()):
            # nothing new, but a sensor dropped out (or came back) since the last verdict:
            # that verdict was made from other evidence, so compute a new one
            fresh = {k for k, f in frames.items() if f is not None} != {
                k for k, f in prev.frames.items() if f is not None}
        if fresh:
            started = time.perf_counter()
            try:
                result: TrackResult = await self._in_pipeline(self.pipeline.process, frames,
                                                              now)
            except Exception:  # a tracking bug must not stop acquisition
                log.exception("tracking pipeline failed on frames %s",
                              {k: None if f is None else f.seq for k, f in frames.items()})
                result = TrackResult.no_target(now, self.settings.estimator,
                                               flags=("no_target", "pipeline_error"),
                                               degraded=True)
            self.metrics.processing.observe(time.perf_counter() - started)
        elif self.paused and prev is not None:
            frames, result = dict(prev.frames), prev.result  # a freeze-frame while paused
        else:
            if prev is not None and not self.paused and any(frames.values()):
                result = prev.result  # nothing new: repeat the last verdict, do not recompute
            else:
                reason = ("paused",) if self.paused else ("no_target", "no_frames")
                result = TrackResult.no_target(now, self.settings.estimator, flags=reason,
                                               degraded=True)
                frames = {sid: None for sid in self.runners}
        if fresh and result.valid and result.x_mm is not None and result.y_mm is not None:
            self._trail.append((float(result.x_mm), float(result.y_mm)))
        self._seq += 1
        wall_time = time.time()
        zones: tuple[ZoneState, ...] = ()
        if self.zone_step is not None:
            try:
                zones = self.zone_step(result, wall_time, self.paused)
            except Exception:  # a zone bug must not stop publication
                log.exception("zone evaluation failed")
        snapshot = Snapshot(seq=self._seq, t_s=now, wall_time=wall_time, mode=self.mode,
                            rig=getattr(self.pipeline, "rig", self.rig), frames=frames,
                            health=self.health(), result=result,
                            trail_mm=tuple(self._trail), paused=self.paused,
                            meta={"estimator": self.settings.estimator}, zones=zones)
        self.metrics.snapshots.inc()
        self.hub.publish(snapshot)


def _driver_counts(source: FrameSource) -> dict[str, Any]:
    """What a chip source counts beyond the frame protocol (absent on replays)."""
    return {"frames_duplicate": getattr(source, "frames_duplicate", 0),
            "frames_corrupt": getattr(source, "frames_corrupt", 0),
            "bus_retries": getattr(source, "bus_retries", 0),
            "warning": getattr(source, "warning", None)}
