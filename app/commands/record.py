"""``tof-tracker record OUT --seconds S [--sim SCENARIO]``: record sensors in real time.

Both paths go through the same frame sources the service uses (``app/service/sources.py``): the
configured VL53L7CX chips through the driver, or, with ``--sim``, emulated chips
(``drivers/emulator.py``) answering from a simulated scenario, through the same driver.
Frames are stamped with seconds since the recording started; with ``--sim`` the
scenario's ground truth is written too (its clock starts with the recording).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.commands._common import add_config_options, settings_from_args
from app.commands.simulate import (
    add_rig_arguments,
    check_choice,
    check_out,
    check_seconds,
    rig_options,
)
from app.console.progress import Ticker, progress
from app.errors import EXIT_INTERRUPTED, CliError

log = logging.getLogger(__name__)


def register(sub: Any) -> None:
    from drivers.sim.scenarios import SCENARIOS
    from drivers.sim.scene import LIGHTINGS

    parser = sub.add_parser(
        "record", help="record the sensors (or the simulated rig) to a file",
        description="Record frames of every sensor in real time to OUT (.jsonl or .jsonl.gz). "
        "With --sim SCENARIO, emulated chips answer from the simulated rig through the real "
        "driver, and ground-truth lines are written.")
    parser.add_argument("out", type=Path, metavar="OUT", help="output file, .jsonl or .jsonl.gz")
    parser.add_argument("--seconds", type=float, required=True, metavar="S",
                        help="how long to record")
    parser.add_argument("--sim", metavar="SCENARIO", default=None,
                        help="record the simulated rig instead: " + ", ".join(SCENARIOS))
    parser.add_argument("--seed", type=int, default=0, metavar="N",
                        help="noise seed of the simulated rig (with --sim)")
    parser.add_argument("--lighting", default=None, metavar="|".join(LIGHTINGS),
                        help="override the scenario's lighting (with --sim)")
    add_rig_arguments(parser)
    parser.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    add_config_options(parser)
    parser.set_defaults(func=_record)


class _Clock:
    """Seconds since the recording started (0 until :meth:`start`)."""

    def __init__(self) -> None:
        self.t0: float | None = None

    def start(self) -> None:
        self.t0 = time.monotonic()

    def __call__(self) -> float:
        return 0.0 if self.t0 is None else time.monotonic() - self.t0


def _record(args: argparse.Namespace) -> int:
    from drivers.sim.scenarios import SCENARIOS

    check_seconds(args.seconds)
    check_out(args.out, args.force)
    rig_flags = (args.imperfect or args.rig != "nominal" or args.rig_seed is not None
                 or args.physics is not None or args.extra)
    if args.sim is None and (args.lighting is not None or args.seed != 0 or rig_flags):
        raise CliError("--lighting, --seed and --imperfect (or --rig, --rig-seed, --physics, "
                       "--extra) only apply with --sim SCENARIO")
    check_choice("--sim", args.sim, SCENARIOS)
    loaded = settings_from_args(args)
    settings = loaded.settings
    clock = _Clock()
    firmware = _firmware(settings)
    upload = _UploadBar(firmware)
    if args.sim is None:
        from app.service.sources import chip_sources

        sources = chip_sources(settings, firmware, upload_progress=upload)
        rig, meta, truth = settings.rig(), {"source": "live"}, None
    else:
        sources, rig, meta, truth = _sim_sources(args, settings, firmware, clock, upload)
    return _run(args, settings.ranging_hz, rig, meta, sources, clock, truth, upload)


class _UploadBar:
    """The driver's firmware-upload progress, drawn on the bar of the sensor being started.

    The chip forgets its firmware at every power-up, so each start uploads it again: about
    1 s per sensor at 1 MHz I2C, 9 s at the Pi's default 100 kHz.
    """

    def __init__(self, firmware: Any) -> None:
        image = getattr(firmware, "image", None)
        self.total_bytes = None if image is None else len(image)
        self.bar = Ticker(None, None)

    def __call__(self, done: int, total: int) -> None:
        self.bar.update(done)

    def open(self, source: Any, resolution: int, ranging_hz: int) -> None:
        """``source.open`` with a bar for its firmware upload."""
        with progress(f"starting {source.sensor_id}: firmware upload", self.total_bytes,
                      unit="kB") as bar:
            self.bar = bar
            source.open(resolution, ranging_hz)
        self.bar = Ticker(None, None)


def _firmware(settings: Any) -> Any:
    from drivers.errors import DriverError
    from drivers.firmware import FirmwareNotFound, InvalidFirmware, load_firmware

    try:
        return load_firmware(settings.firmware_path, settings.state_dir())
    except (DriverError, FirmwareNotFound, InvalidFirmware) as exc:
        raise CliError(str(exc)) from None


def _sim_sources(args: argparse.Namespace, settings: Any, firmware: Any, clock: _Clock,
                 upload: Callable[[int, int], None]
                 ) -> tuple[dict[str, Any], Any, dict[str, Any], Callable[[float], Any]]:
    from app.service.sources import ChipSource
    from drivers.emulator import EmulatedBus
    from drivers.sim.scenarios import make_scenario
    from drivers.vl53l7cx import VL53L7CX

    try:
        scen = make_scenario(args.sim, seed=args.seed, resolution=settings.resolution,
                             ranging_hz=settings.ranging_hz, lighting=args.lighting,
                             **rig_options(args))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    scene = scen.scene
    sources: dict[str, Any] = {}
    for sid in scene.sensor_ids:
        bus = EmulatedBus(scene, sensor_id=sid, scene_clock=clock, bus_label=f"sim-{sid}")

        def make(bus: Any = bus, sid: str = sid) -> Any:
            return VL53L7CX(bus, 0x29, bus_label=f"sim-{sid}", firmware=firmware)

        sources[sid] = ChipSource(sid, make, integration_time_ms=settings.integration_time_ms,
                                  upload_progress=upload)
    rig = scen.nominal_rig()
    meta = {**scen.meta, "source": "sim (emulated chips through the driver)"}
    return sources, rig, meta, scene.truth


def _run(args: argparse.Namespace, ranging_hz: int, rig: Any, meta: dict[str, Any],
         sources: dict[str, Any], clock: _Clock, truth: Callable[[float], Any] | None,
         upload: _UploadBar) -> int:
    from drivers.recording import RecordingHeader

    opened = []
    try:
        for sid, source in sources.items():
            try:
                upload.open(source, rig.resolution, ranging_hz)
            except Exception as exc:
                hint = "" if truth is not None else ("; check the wiring and that I2C is "
                                                     "enabled, or record the simulated rig "
                                                     "with --sim SCENARIO")
                raise CliError(f"sensor {sid}: cannot start ranging: {exc}{hint}") from None
            opened.append(source)
        clock.start()
        t0 = clock.t0
        assert t0 is not None
        items: queue.Queue[Any] = queue.Queue(maxsize=1024)
        stop = threading.Event()
        threads = [threading.Thread(target=_reader, args=(s, items, stop, t0 + args.seconds),
                                    daemon=True, name=f"record-{s.sensor_id}")
                   for s in opened]
        for th in threads:
            th.start()
        header = RecordingHeader.from_rig(rig, ranging_hz, meta)
        with progress(f"recording {args.out.name}", args.seconds, unit="s") as bar:
            counts = _write(args.out, header, items, len(threads), t0, truth, bar)
        stop.set()
        for th in threads:
            th.join(timeout=2.0)
    finally:
        for source in opened:
            try:
                source.close()
            except Exception as exc:  # a failing stop must not lose the file
                log.debug("closing %s: %s", getattr(source, "sensor_id", "?"), exc)
    truths = f" and {counts.truths} truth lines" if truth is not None else ""
    if counts.errors:
        raise CliError(f"{args.out}: recording stopped early: {counts.errors[0]}")
    if counts.interrupted:  # a stop on request: the file is complete, just shorter
        print(f"{args.out}: {counts.frames} frames from {len(opened)} sensors in "
              f"{counts.seconds:.1f} s{truths} (stopped by Ctrl-C)")
        return EXIT_INTERRUPTED
    print(f"{args.out}: {counts.frames} frames from {len(opened)} sensors in "
          f"{args.seconds:g} s{truths}")
    return 0


def _reader(source: Any, items: queue.Queue[Any], stop: threading.Event,
            deadline: float) -> None:
    """Read one sensor until the deadline; put frames (or the error) on the queue."""
    try:
        while not stop.is_set() and time.monotonic() < deadline:
            frame = source.read()
            if frame.t_s >= deadline:
                break
            items.put(frame)
    except Exception as exc:
        items.put(exc if str(exc) else RuntimeError(type(exc).__name__))
    finally:
        items.put(None)


@dataclasses.dataclass
class _Written:
    """What :func:`_write` put in the file, and why it stopped."""

    frames: int = 0
    truths: int = 0
    seconds: float = 0.0
    errors: list[str] = dataclasses.field(default_factory=list)
    interrupted: bool = False


def _write(path: Any, header: Any, items: queue.Queue[Any], n_readers: int, t0: float,
           truth: Callable[[float], Any] | None, bar: Ticker) -> _Written:
    """Write frames (and truth changes) until every reader is done or Ctrl-C is pressed.

    Ctrl-C ends the recording early: what was recorded stays in a complete, closed file.
    """
    from drivers.recording import RecordingWriter

    out = _Written()
    seq: dict[str, int] = {}
    last: Any = "unset"
    done = 0
    with RecordingWriter(path, header) as writer:
        try:
            while done < n_readers:
                item = items.get()
                if item is None:
                    done += 1
                    continue
                if isinstance(item, Exception):
                    out.errors.append(str(item))
                    continue
                t_rec = max(0.0, item.t_s - t0)
                if truth is not None:
                    now = truth(t_rec)
                    if last == "unset" or now != last:
                        writer.truth(t_rec, *(now if now is not None else (None,)))
                        last = now
                k = seq.get(item.sensor_id, 0)
                seq[item.sensor_id] = k + 1
                writer.frame(dataclasses.replace(item, t_s=t_rec, seq=k))
                out.seconds = t_rec
                bar.update(t_rec)
        except KeyboardInterrupt:
            out.interrupted = True
        out.frames, out.truths = writer.frames_written, writer.truths_written
    return out
