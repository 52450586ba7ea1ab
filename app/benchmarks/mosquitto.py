"""A throwaway Debian ``mosquitto`` broker on a free 127.0.0.1 port (benchmarks and tests).

It writes its own config (optionally a password file and a TLS listener) into a work
directory, keeps nothing on disk between starts (``persistence false``, so a restart
loses every retained message, as a broker without persistence does), and can be stopped,
restarted on the same port, or frozen (SIGSTOP) to play a hung broker.
"""

from __future__ import annotations

import os
import pwd
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from app.benchmarks.processes import terminate

MOSQUITTO = "/usr/sbin/mosquitto"
MOSQUITTO_PASSWD = "/usr/bin/mosquitto_passwd"
START_TIMEOUT_S = 10.0


def available() -> bool:
    """True when Debian's broker is installed (``apt-get install mosquitto``)."""
    return Path(MOSQUITTO).is_file() and os.access(MOSQUITTO, os.X_OK)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@dataclass(frozen=True)
class TlsFiles:
    """PEM files for a TLS listener: the CA clients trust, the broker's cert and key."""

    ca: Path
    cert: Path
    key: Path


class Mosquitto:
    """One broker process; ``start``/``stop``/``restart``/``freeze``/``thaw``."""

    def __init__(self, workdir: Path, *, users: dict[str, str] | None = None,
                 tls: TlsFiles | None = None, port: int | None = None) -> None:
        self.workdir = workdir
        self.users = users
        self.tls = tls
        self.port = port or free_port()
        self.proc: subprocess.Popen[bytes] | None = None
        self.log_path = workdir / "mosquitto.log"
        workdir.mkdir(parents=True, exist_ok=True)

    def _write_config(self) -> Path:
        lines = [f"listener {self.port} 127.0.0.1", "persistence false",
                 f"log_dest file {self.log_path}", "log_type error", "log_type warning",
                 "log_type notice", "log_type information", "connection_messages true"]
        if os.geteuid() == 0:  # as root mosquitto drops to user 'mosquitto', which cannot
            lines.append(f"user {pwd.getpwuid(os.getuid()).pw_name}")  # read a 0700 tmp dir
        if self.users is not None:
            passwords = self.workdir / "passwords"
            passwords.unlink(missing_ok=True)
            for i, (user, password) in enumerate(self.users.items()):
                args = [MOSQUITTO_PASSWD, "-b"] + (["-c"] if i == 0 else [])
                subprocess.run([*args, str(passwords), user, password], check=True,
                               capture_output=True)
            lines += ["allow_anonymous false", f"password_file {passwords}"]
        else:
            lines.append("allow_anonymous true")
        if self.tls is not None:
            lines += [f"cafile {self.tls.ca}", f"certfile {self.tls.cert}",
                      f"keyfile {self.tls.key}"]
        path = self.workdir / "mosquitto.conf"
        path.write_text("\n".join(lines) + "\n")
        return path

    def start(self) -> None:
        """Start and wait until the port accepts connections."""
        if not available():
            raise RuntimeError(f"{MOSQUITTO} not found: apt-get install mosquitto")
        config = self._write_config()
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            self.proc = subprocess.Popen([MOSQUITTO, "-c", str(config)],
                                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            if self._wait_listening(deadline):
                return
            err = self._reap()
            if time.monotonic() > deadline:  # e.g. the old socket still in TIME_WAIT
                raise RuntimeError(f"mosquitto did not start on port {self.port}: {err}")
            time.sleep(0.2)

    def _wait_listening(self, deadline: float) -> bool:
        assert self.proc is not None
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                return False
            with socket.socket() as sock:
                sock.settimeout(0.5)
                if sock.connect_ex(("127.0.0.1", self.port)) == 0:
                    return True
            time.sleep(0.05)
        return False

    def _reap(self) -> str:
        proc, self.proc = self.proc, None
        if proc is None:
            return ""
        if proc.poll() is None:
            proc.kill()
        _, err = proc.communicate(timeout=5)
        return err.decode(errors="replace").strip()

    def stop(self) -> None:
        """Terminate (SIGTERM, then SIGKILL) and wait; a frozen broker is thawed first."""
        proc = self.proc
        if proc is None:
            return
        if proc.poll() is None:
            proc.send_signal(signal.SIGCONT)
            terminate(proc, 5)
        self._reap()

    def restart(self) -> None:
        """Stop, then start on the same port: every retained message is gone."""
        self.stop()
        self.start()

    def freeze(self) -> None:
        """SIGSTOP: connections stay open but nothing is read or answered (a hung broker)."""
        assert self.proc is not None
        self.proc.send_signal(signal.SIGSTOP)

    def thaw(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGCONT)

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def log(self) -> str:
        return self.log_path.read_text() if self.log_path.exists() else ""

    def __enter__(self) -> Mosquitto:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
