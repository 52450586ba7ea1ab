"""MQTT: what publishing costs one rig, and ten rigs' worth of publishers on one broker.

Both start Debian's ``mosquitto`` on a free 127.0.0.1 port (skipped with a note when it is
not installed) and feed the real :class:`~app.integrations.mqtt.MqttPublisher` synthetic
15 Hz snapshots of a walking target (``app.benchmarks.snapshot_feed``), so the figures are
the publisher's and the broker's, not the tracking's:

* ``mqtt_publish``: ``on_snapshot_us`` (the hub listener, per snapshot, median/p95), the
  service process's CPU (100 = one core) with and without the publisher attached and the
  difference, messages and bytes per second that reach a subscriber, the broker's CPU;
* ``mqtt_ten_rigs``: ten publishers (node ids ``bench-0`` .. ``bench-9``) in one process
  on one broker: messages per second delivered, position latency (snapshot time -> the
  subscriber's receipt, p50/p99/max, same machine clock), both processes' CPU, and how
  long until all ten are connected and have re-sent everything after a broker restart.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import tempfile
import threading
import time
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import psutil

from app import __version__
from app.benchmarks import mosquitto
from app.benchmarks.framework import BenchOptions, Figures, benchmark, time_call
from app.benchmarks.snapshot_feed import SnapshotMaker, circle, feed
from app.integrations.discovery import Device
from app.integrations.mqtt import MqttPublisher
from app.integrations.mqtt_settings import MqttSettings
from app.service.hub import Hub
from tracking.geometry import Rig, SensorPose

RIGS = 10
SNAPSHOT_HZ = 15.0
NO_BROKER: Figures = {"skipped": f"{mosquitto.MOSQUITTO} not installed (apt-get install "
                      "mosquitto)"}


def _rig() -> Rig:
    return Rig(sensors=(SensorPose("left", 0, 0, 0, 45, 0, 0),
                        SensorPose("right", 940, 0, 0, 135, 0, 0)), resolution=16,
               target_radius_mm=50.0)


def _publisher(port: int, node_id: str) -> MqttPublisher:
    settings = MqttSettings(host="127.0.0.1", port=port, node_id=node_id, reconnect_max_s=1.0)
    device = Device(node_id=node_id, name=node_id, sw_version=__version__,
                    configuration_url="http://127.0.0.1:8000/")
    return MqttPublisher(settings, device, ("left", "right"))


class _Counter:
    """A paho subscriber on ``tof-tracker/#`` counting messages, bytes, position latency."""

    def __init__(self, port: int) -> None:
        import paho.mqtt.client as paho

        self.lock = threading.Lock()
        self.messages = 0
        self.bytes = 0
        self.latency_s: list[float] = []
        self.client = paho.Client(paho.CallbackAPIVersion.VERSION2)
        self.client.on_message = self._on_message
        self.client.connect("127.0.0.1", port)
        self.client.subscribe("tof-tracker/#", qos=1)
        self.client.loop_start()

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        now = time.time()
        with self.lock:
            self.messages += 1
            self.bytes += len(msg.payload)
            if msg.topic.endswith("/position"):
                self.latency_s.append(now - orjson.loads(msg.payload)["t"])

    def reset(self) -> None:
        with self.lock:
            self.messages, self.bytes, self.latency_s = 0, 0, []

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


@contextlib.asynccontextmanager
async def _publishers(port: int, count: int) -> AsyncIterator[list[MqttPublisher]]:
    pubs = [_publisher(port, f"bench-{i}") for i in range(count)]
    for pub in pubs:
        pub.start()
    try:
        deadline = time.monotonic() + 20
        while any(p.status.state != "connected" or p.pending for p in pubs):
            if time.monotonic() > deadline:
                raise RuntimeError("publishers did not connect to the bench broker")
            await asyncio.sleep(0.02)
        yield pubs
    finally:
        await asyncio.gather(*(p.stop() for p in pubs))


async def _feed_all(pubs: list[MqttPublisher], seconds: float) -> int:
    hubs = []
    for pub in pubs:
        hub = Hub()
        hub.add_listener(pub.on_snapshot)
        hubs.append(hub)
    counts = await asyncio.gather(*(
        feed(hub, SnapshotMaker(_rig()), seconds, SNAPSHOT_HZ,
             path=functools.partial(circle, phase=k * 0.6)) for k, hub in enumerate(hubs)))
    return int(sum(counts))


class _CpuClock:
    """A process's CPU since construction, in percent of one core of wall time."""

    def __init__(self, proc: psutil.Process) -> None:
        self.proc = proc
        self.cpu_s = self._cpu_s()
        self.wall_s = time.monotonic()

    def _cpu_s(self) -> float:
        times = self.proc.cpu_times()
        return float(times.user + times.system)

    def percent(self) -> float:
        wall = time.monotonic() - self.wall_s
        return round(100.0 * (self._cpu_s() - self.cpu_s) / wall, 2)


def _listener_cost() -> Figures:
    """Per-snapshot cost of ``on_snapshot`` (no broker needed: messages stay queued)."""
    async def measure() -> Figures:
        pub = _publisher(1, "bench-listener")  # never started: measures the decision only
        maker = SnapshotMaker(_rig())
        t = [0.0]

        def one() -> None:
            t[0] += 1.0 / SNAPSHOT_HZ
            pub.on_snapshot(maker.make(t[0], circle(t[0])))

        return time_call(one, repeats=3000, warmup=300)

    return asyncio.run(measure())


@benchmark("mqtt_publish")
def bench_publish(options: BenchOptions) -> Figures:
    """One rig's MQTT publishing at the default rate: listener cost, CPU, messages/s."""
    if not mosquitto.available():
        return NO_BROKER
    seconds = options.seconds or (2.0 if options.quick else 5.0)
    me = psutil.Process()
    out: Figures = {"on_snapshot_us": _listener_cost(), "snapshot_hz": SNAPSHOT_HZ,
                    "window_s": seconds}
    with tempfile.TemporaryDirectory() as tmp, mosquitto.Mosquitto(Path(tmp)) as broker:
        assert broker.pid is not None
        broker_proc = psutil.Process(broker.pid)
        counter = _Counter(broker.port)
        broker_clock = [_CpuClock(broker_proc)]

        async def with_mqtt() -> int:
            async with _publishers(broker.port, 1) as pubs:
                counter.reset()
                broker_clock[0] = _CpuClock(broker_proc)
                return await _feed_all(pubs, seconds)

        async def without() -> int:
            hub = Hub()
            return await feed(hub, SnapshotMaker(_rig()), seconds, SNAPSHOT_HZ)

        try:
            clock = _CpuClock(me)
            asyncio.run(without())
            base_cpu = clock.percent()
            clock = _CpuClock(me)
            sent = asyncio.run(with_mqtt())
            mqtt_cpu = clock.percent()
            broker_cpu = broker_clock[0].percent()
            time.sleep(0.2)
            with counter.lock:
                messages, nbytes = counter.messages, counter.bytes
        finally:
            counter.close()
    out.update({
        "snapshots": sent,
        "process_cpu_percent_without_mqtt": base_cpu,
        "process_cpu_percent_with_mqtt": mqtt_cpu,
        "publish_cpu_percent": round(max(0.0, mqtt_cpu - base_cpu), 2),
        "messages_per_s": round(messages / seconds, 2),
        "bytes_per_s": round(nbytes / seconds, 1),
        "broker_cpu_percent": broker_cpu,
        "note": "CPU includes the paho test subscriber's thread in this process",
    })
    return out


@benchmark("mqtt_ten_rigs")
def bench_ten_rigs(options: BenchOptions) -> Figures:
    """Ten rigs' publishers on one mosquitto: delivered rate, latency, CPU, restart."""
    if not mosquitto.available():
        return NO_BROKER
    seconds = options.seconds or (3.0 if options.quick else 10.0)
    me = psutil.Process()
    with tempfile.TemporaryDirectory() as tmp, mosquitto.Mosquitto(Path(tmp)) as broker:
        counter = _Counter(broker.port)

        async def run() -> Figures:
            async with _publishers(broker.port, RIGS) as pubs:
                assert broker.pid is not None
                broker_proc = psutil.Process(broker.pid)
                counter.reset()
                broker_clock = _CpuClock(broker_proc)
                clock = _CpuClock(me)
                sent = await _feed_all(pubs, seconds)
                cpu = clock.percent()
                broker_cpu = broker_clock.percent()
                await asyncio.sleep(0.3)
                with counter.lock:
                    messages = counter.messages
                    latency = np.array(counter.latency_s) * 1000.0
                restarted = time.monotonic()
                await asyncio.to_thread(broker.restart)
                deadline = time.monotonic() + 30
                while any(p.status.state != "connected" or p.pending or p.status.connects < 2
                          for p in pubs) and time.monotonic() < deadline:
                    await asyncio.sleep(0.02)
                back_s = time.monotonic() - restarted
                return {
                    "rigs": RIGS, "window_s": seconds, "snapshots": sent,
                    "messages_per_s": round(messages / seconds, 1),
                    "position_latency_ms": {
                        "p50": round(float(np.percentile(latency, 50)), 2),
                        "p99": round(float(np.percentile(latency, 99)), 2),
                        "max": round(float(latency.max()), 2),
                    } if latency.size else None,
                    "publishers_cpu_percent": cpu,
                    "broker_cpu_percent": broker_cpu,
                    "all_back_after_broker_restart_s": round(back_s, 2),
                }

        try:
            return asyncio.run(run())
        finally:
            counter.close()
