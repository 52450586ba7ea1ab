"""The simulated scene rendered in a child process, as a real chip ranges on its own MCU.

An emulated chip renders its scene (ray casting, peak picking, noise: about a millisecond
per 4x4 frame, two at 8x8) when the host reads a new frame. Inside the service that work
would run on the sensors' reading threads and hold the GIL that the WebSocket fan-out also
needs, a cost the real rig never pays: there the chip computes, and the host only waits in
the kernel for the I2C transfer. ``SceneProcess`` stands in for a :class:`~drivers.sim.scene.Scene`
(it has the same ``measure``) and hands the work to a child process holding a copy of the
scene, so the service process carries what it carries on a Pi.

The scene is a pure function of time and frame number, so the copy renders exactly what the
original would, and it can render a sensor's next frame ahead: after frame ``k`` is taken,
frame ``k + 1`` at one period later is requested. When the host then asks for it, the
answer is already here and the reading thread makes no system call for it (each one would
be one more wait for the GIL in a busy process). A prediction that does not match the
request (a frame skipped, a changed setting, the scenario looping) is simply discarded.
Requests and answers travel on a helper thread; a child that dies is restarted at the next
request.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import signal
import subprocess
import sys
import threading
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from tracking.frames import ZoneFrame

log = logging.getLogger(__name__)

START_TIMEOUT_S = 60.0
"""A spawned child imports numpy and the simulator first; a slow SD card takes a while."""
MATCH_TOLERANCE_S = 0.002
"""A prefetched frame serves a request for the same frame number within this scene time."""

Request = tuple[str, int, float, str, int]
"""(sensor id, resolution, scene time, target order, frame number)."""


def _serve(conn: _PipeConnection, scene: Any) -> None:
    """The child: answer requests until told to stop or the service goes away."""
    conn.send(("ready", None))
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        if request is None:
            return
        sensor_id, resolution, t_s, order, seq = request
        try:
            frame = scene.measure(sensor_id, resolution, t_s, target_order=order, seq=seq)
        except Exception as exc:  # a bad request is the caller's error, not the child's end
            conn.send(("error", exc))
        else:
            conn.send(("frame", frame))


def _matches(prefetched: Request, request: Request) -> bool:
    return (prefetched[:2] == request[:2] and prefetched[3:] == request[3:]
            and abs(prefetched[2] - request[2]) <= MATCH_TOLERANCE_S)


class SceneProcess:
    """``measure`` like the scene's, computed in a child process (see the module doc)."""

    def __init__(self, scene: Any) -> None:
        self.scene = scene
        self._cond = threading.Condition()
        self._results: dict[Request, tuple[str, Any]] = {}
        self._unwanted: set[Request] = set()
        self._prefetched: dict[str, Request] = {}
        self._last: dict[str, tuple[float, int]] = {}
        self._requests: queue.SimpleQueue[Request | None] = queue.SimpleQueue()
        self._worker: threading.Thread | None = None
        self._conn: _PipeConnection | None = None
        self._proc: Any = None
        self._closed = False
        self.prefetch_hits = 0
        self.requests = 0

    def measure(self, sensor_id: str, resolution: int, t_s: float, *,
                target_order: str = "strongest", seq: int = 0) -> ZoneFrame:
        """One frame of ``sensor_id`` at scene time ``t_s``, rendered by the child."""
        request: Request = (sensor_id, resolution, float(t_s), target_order, seq)
        with self._cond:
            if self._closed:
                raise RuntimeError("simulator process closed")
            self.requests += 1
            wanted = self._prefetched.pop(sensor_id, None)
            if wanted is not None and _matches(wanted, request):
                self.prefetch_hits += 1
            else:
                if wanted is not None:
                    self._drop(wanted)
                wanted = request
                self._submit(request)
            self._prefetch_after(request)
            while wanted not in self._results:
                self._cond.wait()
            kind, value = self._results.pop(wanted)
        if kind != "frame":
            raise value
        frame: ZoneFrame = value
        return frame

    def close(self) -> None:
        """Stop the helper thread and the child (bounded); later ``measure`` calls raise."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        self._requests.put(None)
        if self._worker is not None:
            self._worker.join(timeout=5.0)
        self._stop_child()

    @property
    def pid(self) -> int | None:
        """The child's process id while it runs (for figures such as its memory)."""
        proc = self._proc
        return None if proc is None else int(proc.pid)

    def __enter__(self) -> SceneProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- under self._cond -----------------------------------------------------------------

    def _submit(self, request: Request) -> None:
        if self._worker is None:
            self._worker = threading.Thread(target=self._run, name="sim-scene-io", daemon=True)
            self._worker.start()
        self._requests.put(request)

    def _prefetch_after(self, request: Request) -> None:
        """Ask for the sensor's next frame, one period (as last seen) later."""
        sensor_id, resolution, t_s, order, seq = request
        last = self._last.get(sensor_id)
        self._last[sensor_id] = (t_s, seq)
        if last is None or seq <= last[1] or t_s <= last[0]:
            return
        period_s = (t_s - last[0]) / (seq - last[1])
        following: Request = (sensor_id, resolution, t_s + period_s, order, seq + 1)
        self._prefetched[sensor_id] = following
        self._submit(following)

    def _drop(self, request: Request) -> None:
        if self._results.pop(request, None) is None:
            self._unwanted.add(request)

    # -- the helper thread ---------------------------------------------------------------

    def _run(self) -> None:
        while True:
            request = self._requests.get()
            if request is None:
                return
            try:
                conn = self._ensure_child()
                conn.send(request)
                result: tuple[str, Any] = conn.recv()
            except (EOFError, OSError, RuntimeError) as exc:
                self._stop_child()
                why = str(exc) or type(exc).__name__
                result = ("error", RuntimeError(f"simulator process failed ({why}); it "
                                                "restarts at the next frame"))
            with self._cond:
                if request in self._unwanted:
                    self._unwanted.discard(request)
                else:
                    self._results[request] = result
                    self._cond.notify_all()

    def _ensure_child(self) -> _PipeConnection:
        if self._conn is not None and self._proc is not None and self._proc.poll() is None:
            return self._conn
        if self._proc is not None:
            log.warning("simulator process exited (code %s); starting a new one",
                        self._proc.returncode)
            self._stop_child()
        # A fresh interpreter (not fork: the service has threads whose locks a forked child
        # would inherit; not multiprocessing's spawn: it re-imports the caller's main
        # script). Requests and answers are pickled over two pipes.
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        proc = subprocess.Popen(child_command(to_child_r, from_child_w),
                                pass_fds=(to_child_r, from_child_w), stdin=subprocess.DEVNULL)
        os.close(to_child_r)
        os.close(from_child_w)
        conn = _PipeConnection(from_child_r, to_child_w)
        try:
            conn.send(self.scene)
            if not conn.poll(START_TIMEOUT_S):
                raise RuntimeError(f"did not start within {START_TIMEOUT_S:g} s")
            conn.recv()
        except (EOFError, OSError) as exc:
            code = _reap(proc)
            conn.close()
            raise RuntimeError(f"exited with code {code} before it was ready; its error is in "
                               "the log above") from exc
        except BaseException:
            _reap(proc)
            conn.close()
            raise
        self._conn, self._proc = conn, proc
        return conn

    def _stop_child(self) -> None:
        conn, proc = self._conn, self._proc
        self._conn, self._proc = None, None
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.send(None)
            conn.close()
        if proc is not None:
            try:
                proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=2.0)


def _reap(proc: subprocess.Popen[bytes]) -> int | None:
    """Kill a child that failed to start (if it still runs) and return its exit code."""
    if proc.poll() is None:
        proc.kill()
    try:
        return proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        return None


def child_command(read_fd: int, write_fd: int) -> list[str]:
    """The child's command line: this same code, whatever the current directory holds.

    ``python -m drivers.sim.process`` would put the current directory first on the path,
    so a service started next to another ``drivers`` package would run that one. ``-P``
    keeps the current directory out; the directory that holds *this* ``drivers`` package
    goes on the path unless it is there already (a source checkout run without install).
    """
    root = str(Path(__file__).resolve().parents[2])
    boot = ("import os, sys\n"
            f"root = {root!r}\n"
            "if all(os.path.realpath(p) != root for p in sys.path if p):\n"
            "    sys.path.insert(0, root)\n"
            "from drivers.sim.process import _child_main\n"
            f"_child_main({read_fd}, {write_fd})\n")
    return [sys.executable, "-P", "-c", boot]


class _PipeConnection:
    """A pickling message channel over a read pipe and a write pipe."""

    def __init__(self, read_fd: int, write_fd: int) -> None:
        self._reader = Connection(read_fd, writable=False)
        self._writer = Connection(write_fd, readable=False)

    def send(self, obj: Any) -> None:
        self._writer.send(obj)

    def recv(self) -> Any:
        return self._reader.recv()

    def poll(self, timeout_s: float) -> bool:
        return self._reader.poll(timeout_s)

    def close(self) -> None:
        self._reader.close()
        self._writer.close()


def _child_main(read_fd: int, write_fd: int) -> None:
    """The child's entry point (see :func:`child_command`).

    Ctrl-C reaches every process of the terminal's group; the service stops this child
    itself (or the child sees the pipe close), so the child ignores it instead of dying
    with a traceback and being restarted during the service's shutdown.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    conn = _PipeConnection(read_fd, write_fd)
    try:
        scene = conn.recv()
    except (EOFError, OSError):
        return
    _serve(conn, scene)
