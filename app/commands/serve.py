"""``tof-tracker serve``: the service (real sensors, the simulated rig, or a replay)."""

from __future__ import annotations

import argparse
import errno
import gc
import logging
import signal
import socket
from pathlib import Path
from typing import Any

from app.commands._common import add_config_options, settings_from_args
from app.config import LoadedSettings, Settings, load_settings
from app.errors import CliError
from app.service.snapshot import Mode

log = logging.getLogger("tof_tracker.serve")

LOCAL_HOSTS = {"127.0.0.1", "localhost", "::1"}
WS_MAX_MESSAGE_BYTES = 64 * 1024
"""uvicorn refuses bigger WebSocket frames itself (close 1009) before our own 4 KiB check."""


def register(sub: Any) -> None:
    parser = sub.add_parser(
        "serve", help="run the tracker service and dashboard",
        description="Serve the live dashboard, REST API, WebSocket and 3D view. Uses the "
        "configured sensors; with no sensors configured and none answering on I2C it runs "
        "the simulated rig (and says so).")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--sim", "--mock", dest="sim", action="store_true",
                      help="use the simulated rig (emulated chips through the real driver)")
    mode.add_argument("--replay", type=Path, metavar="FILE",
                      help="play a recording (.jsonl or .jsonl.gz) instead of sensors")
    parser.add_argument("--speed", type=float, default=1.0, metavar="X",
                        help="replay speed factor (default 1)")
    parser.add_argument("--loop", action="store_true", help="restart the replay at its end")
    parser.add_argument("--calibration", type=Path, metavar="CAL.toml",
                        help="calibration from 'tof-tracker calibrate'")
    add_config_options(parser, service=True)
    parser.set_defaults(func=run)


def probe_i2c(settings: Settings) -> list[str]:
    """Ids of the configured sensors that acknowledge their address on /dev/i2c-<bus>."""
    found = []
    for cfg in settings.sensors:
        if not Path(f"/dev/i2c-{cfg.bus}").exists():
            continue
        try:
            import smbus2

            with smbus2.SMBus(cfg.bus) as bus:
                # Select register page 0 (VL53L7CX: write 0x00 to 0x7FFF): harmless, ACKed.
                bus.i2c_rdwr(smbus2.i2c_msg.write(cfg.address, [0x7F, 0xFF, 0x00]))
            found.append(cfg.id)
        except (OSError, ImportError) as exc:
            log.debug("no sensor %s on bus %d at 0x%02x: %s", cfg.id, cfg.bus, cfg.address, exc)
    return found


def choose_mode(args: argparse.Namespace, loaded: LoadedSettings) -> Mode:
    """replay / sim on request; real when sensors are configured or answer; else sim."""
    if args.replay is not None:
        return "replay"
    if args.sim:
        return "sim"
    if loaded.sensors_configured:
        return "real"
    if probe_i2c(loaded.settings):
        return "real"
    log.warning("no sensors configured and none answered on I2C: running the SIMULATED rig "
                "(configure [[sensors]] to use real ones)")
    return "sim"


def security_warnings(settings: Settings) -> list[str]:
    """What ``serve`` must say loudly before it listens."""
    if settings.host in LOCAL_HOSTS or settings.auth_token is not None:
        return []
    return [f"listening on {settings.host} without an auth_token: anyone on the network can "
            "pause, reconfigure and record; set auth_token (or TOF_TRACKER_AUTH_TOKEN)"]


def _freeze_startup_objects() -> None:
    """Exempt what start-up allocated (modules, classes, the app) from garbage collection.

    A full collection otherwise walks those hundreds of thousands of objects and holds the
    GIL for tens of milliseconds: long enough for a reading thread to miss a 60 Hz frame.
    """
    gc.collect()
    gc.freeze()


def _check_port_free(host: str, port: int) -> None:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            why = "in use" if exc.errno == errno.EADDRINUSE else exc.strerror
            raise CliError(f"cannot listen on {host}:{port}: {why}; pick another with "
                           "--port") from None


def _load_calibration(path: Path | None) -> Any:
    """The calibration ``tof-tracker calibrate`` wrote (CliError naming what is wrong)."""
    if path is None:
        return None
    from app.calibration_file import load_calibration

    return load_calibration(path)


def _replay_setup(args: argparse.Namespace, loaded: LoadedSettings) -> tuple[Settings, Any,
                                                                              Any]:
    from app.service.sources import ReplaySource, ReplayTimeline
    from drivers.recording import RecordingError

    path: Path = args.replay
    if not path.is_file():
        raise CliError(f"--replay {path}: no such file")
    if not args.speed > 0:
        raise CliError(f"--speed {args.speed}: must be greater than 0")
    try:
        timeline = ReplayTimeline(path, speed=args.speed, loop=args.loop)
    except (RecordingError, ValueError, OSError) as exc:
        raise CliError(f"--replay {path}: {exc}") from None
    header = timeline.header
    rig = header.rig(loaded.settings.distance_model)
    base = loaded.settings.model_dump()
    base.update(
        resolution=header.resolution,
        ranging_hz=max(1, round(header.ranging_hz)),
        target_radius_mm=header.target_radius_mm,
        integration_time_ms=min(loaded.settings.integration_time_ms,
                                int(1000 / max(1, round(header.ranging_hz)))),
        sensors=[{"id": s.id, "bus": n, "x_mm": s.x_mm, "y_mm": s.y_mm, "z_mm": s.z_mm,
                  "yaw_deg": s.yaw_deg, "pitch_deg": s.pitch_deg, "roll_deg": s.roll_deg,
                  "mirrored": s.mirrored}
                 for n, s in enumerate(header.sensors)],
    )
    base.pop("baseline_mm", None)
    settings = load_settings(base, use_env=False, search_default_files=False).settings
    ids = [s.id for s in header.sensors]

    def sources() -> dict[str, Any]:
        return {sid: ReplaySource(sid, timeline) for sid in ids}

    log.info("replaying %s at %gx%s", path, args.speed, " (looping)" if args.loop else "")
    return settings, rig, sources


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from app.web.main import create_app

    loaded = settings_from_args(args)
    settings = loaded.settings
    mode = choose_mode(args, loaded)
    calibration = _load_calibration(args.calibration or settings.calibration_path)
    rig = None
    sources = None
    firmware = None
    if mode == "replay":
        settings, rig, sources = _replay_setup(args, loaded)
    else:
        from drivers.firmware import load_firmware

        try:
            firmware = load_firmware(settings.firmware_path, settings.state_dir())
        except Exception as exc:  # FirmwareNotFound / InvalidFirmware carry the how-to
            raise CliError(str(exc)) from None
        if firmware.warning:
            log.warning("%s", firmware.warning)
    sim = None
    if mode == "sim":
        from app.service.sources import sim_rig

        # the scene renders in a child process, as a real chip ranges on its own MCU
        sim = sim_rig(settings, firmware, render_process=True)
        sources = lambda: sim.sources  # noqa: E731
    for warning in security_warnings(settings):
        log.warning("%s", warning)
    _check_port_free(settings.host, settings.port)
    app = create_app(settings, mode, sources=sources, rig=rig, calibration=calibration,
                     firmware=firmware)
    log.info("tof-tracker %s mode on http://%s:%d/", mode, settings.host, settings.port)
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_config=None,
                            ws_max_size=WS_MAX_MESSAGE_BYTES, lifespan="on",
                            log_level=settings.log_level, access_log=False,
                            timeout_graceful_shutdown=3)
    server = uvicorn.Server(config)
    # uvicorn stops gracefully on SIGINT/SIGTERM once it runs, then re-raises the signal.
    # Our own handler, installed first, covers a signal during start-up and absorbs the
    # re-raise: a stop on request is a clean exit with status 0.
    def stop(signum: int, frame: object) -> None:
        server.should_exit = True

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    _freeze_startup_objects()
    try:
        server.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if sim is not None:
            sim.close()
    return 0 if server.started else 1
