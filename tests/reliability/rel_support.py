"""Support for the reliability tests: the real service over the emulated rig, observed.

``ObservedService`` runs ``create_app`` in sim mode with both chips on their own
``EmulatedBus`` (so faults can be armed per sensor), and records everything the real
acquisition loop produces: every frame (through ``acquisition.frame_listeners``, the hook
the recorder uses), every published snapshot (through ``hub.add_listener``, what every view
sees) and the loop's retry log lines. Fakes stop at the bus: driver, sources, acquisition,
pipeline, hub and REST are the production code.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient
from machine_stalls import MachineStalls, machine_stalls, unexplained_holes
from service_support import frozen_heap
from service_support import make_settings as make_settings

from app.config import Settings
from app.service.acquisition import Backoff
from app.service.snapshot import Snapshot
from app.service.sources import SimRig, sim_rig
from app.web.main import create_app
from drivers.sim.scene import Scene
from tracking.frames import ZoneFrame

TARGET_XY_MM = (470.0, 500.0)
"""A still target in the middle of the paper's frame, seen by both sensors."""

TEST_BACKOFF = Backoff(initial_s=0.01, max_s=0.04, fail_after=4, open_timeout_s=20.0,
                       read_timeout_s=5.0)
"""Retry policy in tens of milliseconds: 0.01, 0.02, 0.04, 0.04, ... (failed from the 4th)."""


@dataclass
class RetryLog:
    """One 'next attempt in' line of the acquisition loop."""

    sensor: str
    state: str
    delay_s: float
    failures: int


class _RetryHandler(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[RetryLog] = []

    def emit(self, record: logging.LogRecord) -> None:
        # app.service.acquisition logs: "sensor %s: %s; %s, next attempt in %.1f s" with
        # args (sensor, error, state, delay) and extra={"sensor", "failures"}.
        if "next attempt" not in record.msg or not isinstance(record.args, tuple):
            return
        sensor, _error, state, delay = record.args
        self.records.append(RetryLog(str(sensor), str(state), float(delay),  # type: ignore[arg-type]
                                     int(getattr(record, "failures", -1))))


@dataclass
class ObservedService:
    """The running service plus what it published (see module doc)."""

    client: TestClient
    rig: SimRig
    settings: Settings
    service: Any
    stalls: MachineStalls
    """When the machine stopped running the test (a frame lost then is not the code's)."""
    snapshots: list[Snapshot] = field(default_factory=list)
    frames: dict[str, list[ZoneFrame]] = field(default_factory=dict)
    retries: list[RetryLog] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def on_snapshot(self, snap: Snapshot) -> None:
        with self._lock:
            self.snapshots.append(snap)

    def on_frame(self, frame: ZoneFrame) -> None:
        with self._lock:
            self.frames.setdefault(frame.sensor_id, []).append(frame)

    def snapshots_since(self, index: int) -> list[Snapshot]:
        with self._lock:
            return list(self.snapshots[index:])

    def frames_of(self, sensor_id: str) -> list[ZoneFrame]:
        with self._lock:
            return list(self.frames.get(sensor_id, []))

    def health(self) -> Any:
        return self.client.get("/api/health").json()

    def position(self) -> Any:
        return self.client.get("/api/position").json()

    def wait(self, predicate: Callable[[], bool], what: str, timeout_s: float = 15.0) -> None:
        """Poll until ``predicate()``; fail naming ``what`` and the last health body."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.02)
        raise AssertionError(f"never: {what}; health: {self.health()}")

    def wait_healthy(self) -> None:
        """Both sensors ok with a few frames, and a valid two-sensor position."""
        def ok() -> bool:
            sensors = self.health()["sensors"].values()
            pos = self.position()
            return (all(s["state"] == "ok" and s["frames"] >= 3 for s in sensors)
                    and pos["valid"] and not pos["degraded"])
        self.wait(ok, "both sensors ok and a valid, non-degraded position")


@contextmanager
def observed_service(tmp_path: Path, firmware: Any, backoff: Backoff = TEST_BACKOFF,
                     target_xy_mm: tuple[float, float] | None = TARGET_XY_MM,
                     **settings_values: Any) -> Iterator[ObservedService]:
    """The real service on the emulated rig, with every frame/snapshot/retry recorded."""
    settings = make_settings(tmp_path, **settings_values)
    rig = sim_rig(settings, firmware, scene=Scene.paper_rig(target_xy_mm=target_xy_mm))
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=backoff)
    service = app.state.service
    handler = _RetryHandler()
    acq_log = logging.getLogger("app.service.acquisition")
    acq_log.addHandler(handler)
    old_level = acq_log.level
    acq_log.setLevel(logging.INFO)
    try:
        with frozen_heap(), machine_stalls() as stalls, TestClient(app) as client:
            obs = ObservedService(client, rig, settings, service, stalls,
                                  retries=handler.records)
            service.hub.add_listener(obs.on_snapshot)
            service.acquisition.frame_listeners.append(obs.on_frame)
            yield obs
    finally:
        acq_log.removeHandler(handler)
        acq_log.setLevel(old_level)


def invented_positions(snaps: list[Snapshot], max_age_s: float) -> list[str]:
    """Published snapshots that show a position made from data too old or too thin.

    The issue's "never invented from stale data", as rules on what every view sees:
    * no frame older than ``max_age_s`` at publication is part of a snapshot;
    * a valid position with a sensor's frame missing is flagged ``degraded`` (the
      estimate says ``single_sensor``, or ``coasting`` when the tracker bridges a gap);
    * with no sensor frame at all there is no valid position.
    """
    problems = []
    for s in snaps:
        present = [sid for sid, f in s.frames.items() if f is not None]
        for sid, f in s.frames.items():
            # +20 ms: the loop ages a frame from when it received it, a thread hop after
            # the worker stamped ``t_s``; anything staler than that is a real violation
            if f is not None and s.t_s - f.t_s > max_age_s + 0.02:
                problems.append(f"snapshot {s.seq}: {sid} frame {s.t_s - f.t_s:.3f} s old")
        r = s.result
        if r.valid and not present:
            problems.append(f"snapshot {s.seq}: valid position with no frame at all")
        elif r.valid and len(present) < len(s.frames) and not r.degraded:
            problems.append(f"snapshot {s.seq}: valid position from {present} only, flags "
                            f"{list(r.flags)}, degraded={r.degraded}")
    return problems


def faulted_frames_used(snaps: list[Snapshot]) -> list[str]:
    """Snapshots that use a frame of a sensor health reports as not ``ok``, or that show a
    non-degraded position while a sensor is retrying/failed (health and position disagree).
    """
    problems = []
    for s in snaps:
        down = [sid for sid, h in s.health.items() if h.state != "ok"]
        for sid in down:
            f = s.frames.get(sid)
            if f is not None:
                problems.append(f"snapshot {s.seq}: {sid} is {s.health[sid].state} but its "
                                f"frame seq {f.seq} ({s.t_s - f.t_s:.3f} s old) is used")
        if s.result.valid and down and not s.result.degraded:
            problems.append(f"snapshot {s.seq}: {down} not ok, yet the position is valid and "
                            "not degraded")
    return problems


def seq_holes(obs: ObservedService, frames: list[ZoneFrame]) -> list[tuple[int, int]]:
    """Consecutive frame seqs that are not +1 apart (the driver counts chip frames) and
    that no stall of the machine itself explains (``tests/machine_stalls.py``)."""
    reader = f"sensor-{frames[0].sensor_id}" if frames else None   # its executor's thread
    return unexplained_holes([(f.seq, f.t_s) for f in frames], obs.stalls,
                             1.0 / obs.settings.ranging_hz, reader)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now (for subprocesses that cannot take port 0)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


@contextmanager
def uvicorn_on_loopback(app: Any) -> Iterator[str]:
    """``app`` under uvicorn in a thread on a free 127.0.0.1 port, ready (health 200)."""
    import httpx
    import uvicorn

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,
                                           log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, name="test-uvicorn", daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if server.started:
                with contextlib.suppress(httpx.HTTPError):
                    if httpx.get(f"{url}/api/health", timeout=5).is_success:
                        break
            time.sleep(0.05)
        else:
            raise AssertionError("uvicorn did not come up with a delivering sensor")
        yield url
    finally:
        server.should_exit = True
        thread.join(timeout=15)
