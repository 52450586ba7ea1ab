"""Helpers for the MQTT tests: an independent subscriber, TLS files, synthetic snapshots."""

from __future__ import annotations

import asyncio
import contextlib
import datetime as dt
import ipaddress
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import paho.mqtt.client as paho
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from app.benchmarks.mosquitto import TlsFiles, free_port
from app.integrations.commands import Controls
from app.integrations.discovery import Device
from app.integrations.mqtt import MqttPublisher
from app.integrations.mqtt_settings import MqttSettings
from app.integrations.zone_feed import ZoneFeed

PASSWORD = "correct-horse-battery"


@dataclass(frozen=True)
class Received:
    topic: str
    payload: bytes
    retain: bool
    at_s: float

    def json(self) -> Any:
        return json.loads(self.payload)

    @property
    def text(self) -> str:
        return self.payload.decode()


@dataclass
class Subscriber:
    """A plain paho client in its own thread that records everything it receives."""

    port: int
    topics: tuple[str, ...] = ("#",)
    username: str | None = None
    password: str | None = None
    ca_file: Path | None = None
    messages: list[Received] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self._connected = threading.Event()
        self._client = paho.Client(paho.CallbackAPIVersion.VERSION2)
        if self.username is not None:
            self._client.username_pw_set(self.username, self.password)
        if self.ca_file is not None:
            self._client.tls_set(ca_certs=str(self.ca_file))
        self._client.on_connect = self._on_connect
        self._client.on_message = self._on_message

    def _on_connect(self, client: paho.Client, userdata: Any, flags: Any, rc: Any,
                    props: Any = None) -> None:
        for topic in self.topics:
            client.subscribe(topic, qos=1)
        self._connected.set()

    def _on_message(self, client: paho.Client, userdata: Any, msg: paho.MQTTMessage) -> None:
        with self._lock:
            self.messages.append(Received(msg.topic, bytes(msg.payload), bool(msg.retain),
                                          time.monotonic()))

    def __enter__(self) -> Subscriber:
        self._client.connect("127.0.0.1", self.port)
        self._client.loop_start()
        assert self._connected.wait(10), "test subscriber could not connect"
        time.sleep(0.1)  # the SUBACK
        return self

    def __exit__(self, *exc: object) -> None:
        self._client.disconnect()
        self._client.loop_stop()

    def publish(self, topic: str, payload: str | bytes, retain: bool = False) -> None:
        self._client.publish(topic, payload, qos=1, retain=retain).wait_for_publish(5)

    def snapshot(self) -> list[Received]:
        with self._lock:
            return list(self.messages)

    def on(self, topic: str) -> list[Received]:
        return [m for m in self.snapshot() if m.topic == topic]

    def latest(self) -> dict[str, Received]:
        """The last message per topic (what a late subscriber would be told)."""
        out: dict[str, Received] = {}
        for m in self.snapshot():
            out[m.topic] = m
        return out

    def clear(self) -> None:
        with self._lock:
            self.messages.clear()

    def wait_for(self, predicate: Callable[[list[Received]], bool],
                 timeout_s: float = 10.0, what: str = "condition") -> list[Received]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            got = self.snapshot()
            if predicate(got):
                return got
            time.sleep(0.02)
        topics = sorted({m.topic for m in self.snapshot()})
        raise AssertionError(f"{what} not seen within {timeout_s} s; topics seen: {topics}")

    def wait_topic(self, topic: str, payload: bytes | None = None,
                   timeout_s: float = 10.0) -> Received:
        def seen(ms: list[Received]) -> bool:
            return any(m.topic == topic and (payload is None or m.payload == payload)
                       for m in ms)

        self.wait_for(seen, timeout_s, f"{topic} = {payload!r}")
        return [m for m in self.snapshot() if m.topic == topic
                and (payload is None or m.payload == payload)][-1]


def retained(port: int, topic_filter: str, settle_s: float = 0.5,
             **auth: Any) -> dict[str, Received]:
    """What the broker holds retained under ``topic_filter`` (a fresh subscriber's view)."""
    with Subscriber(port, (topic_filter,), **auth) as sub:
        time.sleep(settle_s)
        return {m.topic: m for m in sub.snapshot() if m.retain and m.payload}


def make_tls_files(directory: Path) -> TlsFiles:
    """A throwaway CA and a server certificate for 127.0.0.1 / localhost, signed by it."""
    directory.mkdir(parents=True, exist_ok=True)
    now = dt.datetime.now(dt.UTC)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "tof-tracker test CA")])
    ca_cert = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
               .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now - dt.timedelta(minutes=5))
               .not_valid_after(now + dt.timedelta(days=1))
               .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True,
                                            crl_sign=True, content_commitment=False,
                                            key_encipherment=False, data_encipherment=False,
                                            key_agreement=False, encipher_only=False,
                                            decipher_only=False), critical=True)
               .sign(ca_key, hashes.SHA256()))
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "localhost")]))
            .issuer_name(ca_name).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=1))
            .add_extension(x509.SubjectAlternativeName([
                x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .sign(ca_key, hashes.SHA256()))
    files = TlsFiles(ca=directory / "ca.pem", cert=directory / "server.pem",
                     key=directory / "server.key")
    files.ca.write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
    files.cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    files.key.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                            serialization.PrivateFormat.TraditionalOpenSSL,
                                            serialization.NoEncryption()))
    return files


def mqtt_settings(port: int, **values: Any) -> MqttSettings:
    """Settings for a test publisher: 127.0.0.1, fast reconnects, node ``rig-a``."""
    values.setdefault("node_id", "rig-a")
    values.setdefault("reconnect_max_s", 0.5)
    return MqttSettings(host="127.0.0.1", port=port, **values)


def device(node_id: str = "rig-a") -> Device:
    return Device(node_id=node_id, name=f"ToF tracker {node_id}", sw_version="0.1.0",
                  configuration_url="http://127.0.0.1:8000/")


@contextlib.asynccontextmanager
async def running(settings: MqttSettings, *, zones: ZoneFeed | None = None,
                  controls: Controls | None = None) -> AsyncIterator[MqttPublisher]:
    """A started publisher, stopped (``offline`` published) on exit."""
    pub = MqttPublisher(settings, device(settings.node_id), ("left", "right"), zones=zones,
                        controls=controls)
    pub.start()
    try:
        yield pub
    finally:
        await pub.stop()


async def wait_state(pub: MqttPublisher, state: str, timeout_s: float = 10.0) -> None:
    deadline = asyncio.get_running_loop().time() + timeout_s
    while pub.status.state != state:
        if asyncio.get_running_loop().time() > deadline:
            raise AssertionError(f"publisher state {pub.status.state!r}, wanted {state!r}; "
                                 f"last error: {pub.status.last_error}")
        await asyncio.sleep(0.02)


async def wait_flushed(pub: MqttPublisher, timeout_s: float = 10.0) -> None:
    """Until the publisher is connected and the broker acknowledged everything queued."""
    await wait_state(pub, "connected", timeout_s)
    deadline = asyncio.get_running_loop().time() + timeout_s
    while pub.pending or pub.status.state != "connected":
        if asyncio.get_running_loop().time() > deadline:
            raise AssertionError(f"{pub.pending} messages still pending")
        await asyncio.sleep(0.02)


@contextlib.contextmanager
def serve_process(tmp_path: Path, broker_port: int, node_id: str,
                  *extra_env: tuple[str, str]) -> Iterator[tuple[subprocess.Popen[str], str]]:
    """``tof-tracker serve --sim --no-3d`` with MQTT set by environment, in its own process
    group; yields (process, base URL) once healthy. Whatever is left is killed on exit."""
    http_port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("TOF_TRACKER_")}
    env.update({"TOF_TRACKER_MQTT__HOST": "127.0.0.1",
                "TOF_TRACKER_MQTT__PORT": str(broker_port),
                "TOF_TRACKER_MQTT__NODE_ID": node_id, **dict(extra_env)})
    proc = subprocess.Popen([sys.executable, "-m", "app", "serve", "--sim", "--no-3d",
                             "--port", str(http_port), "--data-dir", str(tmp_path / "data")],
                            env=env, cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    base = f"http://127.0.0.1:{http_port}"
    try:
        deadline = time.monotonic() + 40
        while True:
            assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{base}/api/health", timeout=1).status_code == 200:
                    break
            assert time.monotonic() < deadline, "serve did not become healthy in 40 s"
            time.sleep(0.2)
        yield proc, base
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=15)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # the group we started: the sim's child too
        proc.communicate(timeout=5)
