"""Running the real ``tof-tracker`` console script the way a user's shell does."""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shutil
import socket
import struct
import subprocess
import sys
import termios
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def console_script() -> str:
    """The installed ``tof-tracker`` next to this interpreter (what the README runs)."""
    script = Path(sys.executable).with_name("tof-tracker")
    found = str(script) if script.exists() else shutil.which("tof-tracker")
    if found is None:
        pytest.fail("the tof-tracker console script is not installed (pip install -e .)")
    return found


def clean_env(**extra: str) -> dict[str, str]:
    """This environment without TOF_TRACKER_* settings a developer may have exported."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("TOF_TRACKER_")}
    env.update(extra)
    return env


def run(*args: str, cwd: Path | None = None, timeout: float = 120.0,
        **popen: object) -> subprocess.CompletedProcess[str]:
    """``tof-tracker ARGS`` to completion, stdout and stderr captured."""
    return subprocess.run([console_script(), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd, env=clean_env(), **popen)  # type: ignore[call-overload]


def run_into_closed_pipe(*args: str, cwd: Path | None = None
                         ) -> subprocess.CompletedProcess[str]:
    """``tof-tracker ARGS | head -0``, made deterministic: the reader has gone already."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        return subprocess.run([console_script(), *args], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, timeout=120, cwd=cwd,
                              env=clean_env())
    finally:
        os.close(write_end)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def wait_until(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    pytest.fail(f"timed out after {timeout_s:g} s waiting for {what}")


@contextlib.contextmanager
def started(args: Sequence[str], cwd: Path) -> Iterator[subprocess.Popen[str]]:
    """``tof-tracker ARGS`` in its own process group, as a shell job is; killed at the end."""
    proc = subprocess.Popen([console_script(), *args], cwd=cwd, env=clean_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
            proc.wait(timeout=10)


def ctrl_c(proc: subprocess.Popen[str], timeout_s: float = 30.0) -> tuple[str, str]:
    """Press Ctrl-C: SIGINT to the whole process group, as the terminal sends it."""
    os.killpg(proc.pid, 2)
    return proc.communicate(timeout=timeout_s)


def run_on_terminal(*args: str, cwd: Path | None = None, timeout: float = 120.0,
                    columns: int = 120) -> tuple[int, str, str]:
    """Run with stderr on a pseudo-terminal (stdout captured): what a user's screen shows.

    Returns the exit status, stdout, and the terminal's text with the escape codes removed.
    """
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, columns, 0, 0))
    chunks: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO once the child has closed its end
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    env = clean_env(TERM="xterm-256color", COLUMNS=str(columns))
    env.pop("NO_COLOR", None)
    try:
        proc = subprocess.run([console_script(), *args], stdout=subprocess.PIPE,
                              stderr=slave, text=True, timeout=timeout, cwd=cwd, env=env)
    finally:
        os.close(slave)
    reader.join(timeout=10)
    os.close(master)
    screen = ANSI.sub("", b"".join(chunks).decode("utf-8", "replace"))
    return proc.returncode, proc.stdout, screen
