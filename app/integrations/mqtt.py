"""The MQTT publisher: snapshots in (never blocking), retained states and HA discovery out.

The acquisition hands every snapshot to :meth:`MqttPublisher.on_snapshot`, a synchronous
hub listener that only decides what changed and drops the messages into the
:class:`~app.integrations.outbox.Outbox` (one slot per topic, newest wins). One task owns
the connection: connect, subscribe, send the full state (discovery configs, ``online``,
every retained state), then send whatever the outbox holds, one message at a time, each
acknowledged by the broker (QoS 1) within :data:`PUBLISH_TIMEOUT_S`, else the connection
counts as hung and is replaced. Any failure leads to a new attempt after a doubling,
jittered delay capped at ``mqtt.reconnect_max_s``; the rest of the service never notices.

The will (``offline``, retained) is registered with every connection, so the broker
announces a rig that dies; a clean stop publishes ``offline`` itself.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
import ssl
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import aiomqtt
import orjson

from app.integrations import connection
from app.integrations.commands import CommandHandler, Controls
from app.integrations.discovery import OFFLINE, ONLINE, Device, Discovery, EntityConfig
from app.integrations.mqtt_settings import MqttSettings
from app.integrations.outbox import Message, Outbox
from app.integrations.states import (
    PositionGate,
    PresenceDebounce,
    SensorReporter,
    dumps,
    on_off,
    position_payload,
)
from app.integrations.topics import Topics
from app.integrations.zone_feed import ZoneFeed, ZoneState
from app.service.acquisition import Backoff
from app.service.snapshot import Snapshot

log = logging.getLogger(__name__)

PUBLISH_TIMEOUT_S = 5.0
"""A broker that does not acknowledge a message within this long is treated as hung."""
GOODBYE_TIMEOUT_S = 2.0
"""How long a clean stop waits to publish ``offline`` and disconnect."""


@dataclass
class MqttStatus:
    """The connection as ``/api/health`` reports it."""

    state: str = "connecting"
    """connecting, connected, reconnecting, unreachable, auth_failed, tls_failed, stopped."""
    last_error: str | None = None
    connected_since: float | None = None
    retry_at_s: float | None = None
    attempts: int = 0
    connects: int = 0
    failures: int = 0
    """Consecutive failed attempts (the backoff's exponent)."""
    published: int = 0


class MqttPublisher:
    """One rig's MQTT presence: states, discovery, optional commands, its own connection."""

    def __init__(self, settings: MqttSettings, device: Device, sensor_ids: Sequence[str], *,
                 zones: ZoneFeed | None = None, controls: Controls | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if settings.host is None:
            raise ValueError("mqtt.host is not set: MQTT is off")
        self.settings = settings
        self.topics = Topics.from_settings(settings)
        self.discovery = Discovery(self.topics, device)
        self.outbox = Outbox()
        self.status = MqttStatus()
        self._clock = clock
        self._sensor_ids = tuple(sensor_ids)
        self._zone_feed = zones
        self._zones: dict[str, ZoneState] = {}
        self._retained: dict[str, Message] = {}
        """What the broker should hold for this rig: every retained state and config."""
        self._configs: dict[str, Message] = {}
        self._gate = PositionGate(settings.position_hz, settings.position_min_change_mm,
                                  settings.position_heartbeat_s)
        self._presence = PresenceDebounce(settings.presence_off_delay_s)
        self._reporter = SensorReporter(settings.diagnostics_interval_s)
        self._commands = (CommandHandler(controls, self.topics, self._put)
                          if settings.commands and controls is not None else None)
        self._command_tasks: set[asyncio.Task[None]] = set()
        self._controls_state: tuple[bool, str] | None = None
        self._backoff = Backoff(initial_s=1.0, max_s=settings.reconnect_max_s)
        self._stop = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._tls: ssl.SSLContext | None = None
        self._last_logged: str | None = None
        self._in_flight: Message | None = None
        if zones is not None:
            self._zones = {z.id: z for z in zones.zone_states()}
        self._publish_configs()
        for zone in self._zones.values():
            self._put(Message(self.topics.zone(zone.id), on_off(zone.occupied)))

    # -- life cycle ---------------------------------------------------------------------

    def start(self) -> None:
        """Start the connection task (call from the running loop)."""
        self._tls = connection.tls_context(self.settings)
        self._task = asyncio.create_task(self._run(), name=f"mqtt-{self.topics.node_id}")

    async def stop(self) -> None:
        """Publish ``offline``, disconnect cleanly (bounded), end every task."""
        self._stop.set()
        task, self._task = self._task, None
        if task is not None:
            if self.status.state != "connected":
                task.cancel()
            try:
                async with asyncio.timeout(GOODBYE_TIMEOUT_S + 1.0):
                    await asyncio.gather(task, return_exceptions=True)
            except TimeoutError:
                task.cancel()
                await asyncio.gather(task, return_exceptions=True)
        for command in list(self._command_tasks):
            command.cancel()
        await asyncio.gather(*self._command_tasks, return_exceptions=True)
        self.status.state = "stopped"
        self.status.connected_since = None

    # -- snapshots in (event loop, synchronous, never blocks) ---------------------------

    def on_snapshot(self, snap: Snapshot) -> None:
        """Turn a snapshot into the state messages due now (hub listener)."""
        now = snap.t_s
        if self._gate.open(now):
            payload = position_payload(snap)
            if self._gate.due(now, payload):
                self._put(Message(self.topics.position, dumps(payload)))
        present = self._presence.update(now, bool(snap.result.valid))
        if present is not None:
            self._put(Message(self.topics.presence, on_off(present)))
        for health in snap.health.values():
            report = self._reporter.report(now, health)
            if report is not None:
                self._put(Message(self.topics.sensor(health.sensor_id), dumps(report)))
        if self._commands is not None:
            controls = (snap.paused, snap.meta.get("estimator", snap.result.estimator))
            if controls != self._controls_state:
                self._controls_state = controls
                self._put(Message(self.topics.paused, on_off(controls[0])))
                self._put(Message(self.topics.estimator, controls[1].encode()))
        if self._zone_feed is not None:
            self.zones_changed()

    def zones_changed(self) -> None:
        """Bring zone configs and states up to date with the feed (add, remove, ON/OFF)."""
        if self._zone_feed is None:
            return
        new = {z.id: z for z in self._zone_feed.zone_states()}
        old = self._zones
        if [(z.id, z.name) for z in new.values()] != [(z.id, z.name) for z in old.values()]:
            self._zones = new
            self._publish_configs()
            for gone in old.keys() - new.keys():
                self._put(Message(self.topics.zone(gone), b""))
        self._zones = new
        for zone in new.values():
            before = old.get(zone.id)
            if before is None or before.occupied != zone.occupied:
                self._put(Message(self.topics.zone(zone.id), on_off(zone.occupied)))

    # -- what the broker should hold ------------------------------------------------------

    def _put(self, message: Message) -> None:
        if message.retain:
            if message.payload:
                self._retained[message.topic] = message
            else:
                self._retained.pop(message.topic, None)
        self.outbox.put(message)

    def entities(self) -> list[EntityConfig]:
        """Every discovery config this rig publishes now."""
        return self.discovery.all(self._sensor_ids, self._zones.values(),
                                  commands=self._commands is not None)

    def _publish_configs(self) -> None:
        """Queue configs that are new or changed and delete the ones no longer wanted."""
        wanted: dict[str, Message] = {}
        if self.settings.discovery:
            for entity in self.entities():
                topic = self.discovery.topic(entity)
                wanted[topic] = Message(topic, orjson.dumps(entity.payload))
        for topic in self._configs.keys() - wanted.keys():
            self._put(Message(topic, b""))
        for topic, message in wanted.items():
            if self._configs.get(topic) != message:
                self._put(message)
        self._configs = wanted

    def _queue_everything(self) -> None:
        """After a (re)connect or HA's ``online``: configs, then ``online``, then states."""
        for message in self._configs.values():
            self.outbox.put(message)
        self.outbox.put(Message(self.topics.availability, ONLINE.encode()))
        for topic, message in self._retained.items():
            if topic not in self._configs:
                self.outbox.put(message)

    # -- the connection -------------------------------------------------------------------

    async def _run(self) -> None:
        while not self._stop.is_set():
            self.status.attempts += 1
            try:
                await self._connect_and_serve()
            except asyncio.CancelledError:
                raise
            except connection.ConnectFailed as exc:
                self._failed(exc.state, str(exc))
            except Exception as exc:  # a lost or hung connection: never fatal
                self._failed("reconnecting", connection.lost_message(self.settings.broker, exc))
            if self._stop.is_set():
                break
            delay = self._backoff.delay_s(max(1, self.status.failures))
            delay *= random.uniform(0.8, 1.2)  # rigs that lost one broker do not return in step
            self.status.retry_at_s = self._clock() + delay
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(delay):
                    await self._stop.wait()
            self.status.retry_at_s = None

    async def _connect_and_serve(self) -> None:
        conn = connection.new_client(self.settings, self.topics.availability, OFFLINE, self._tls)
        await connection.connect(conn, self.settings)
        try:
            self._connected()
            await self._session(conn)
        finally:
            with contextlib.suppress(Exception, asyncio.CancelledError):
                async with asyncio.timeout(GOODBYE_TIMEOUT_S):
                    await conn.__aexit__(None, None, None)
            connection.force_close(conn)
            self.status.connected_since = None

    async def _session(self, client: aiomqtt.Client) -> None:
        t = self.topics
        await client.subscribe(t.configs_filter, qos=1)
        await client.subscribe(t.zones_filter, qos=1)
        if self.settings.discovery:
            await client.subscribe(t.ha_status, qos=1)
        if self._commands is not None:
            await client.subscribe(t.commands_filter, qos=1)
        self._queue_everything()
        tasks = {asyncio.create_task(self._send_loop(client), name="mqtt-send"),
                 asyncio.create_task(self._receive_loop(client), name="mqtt-receive"),
                 asyncio.create_task(self._stop.wait(), name="mqtt-stop")}
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        for task in done:
            if task.get_name() == "mqtt-stop":
                await self._goodbye(client)
                return
            exc = task.exception()
            if exc is not None:
                raise exc
        raise aiomqtt.MqttError("the connection ended")

    async def _send_loop(self, client: aiomqtt.Client) -> None:
        while True:
            message = self._in_flight = await self.outbox.get()
            try:
                await client.publish(message.topic, message.payload, qos=message.qos,
                                     retain=message.retain, timeout=PUBLISH_TIMEOUT_S)
            except BaseException as exc:
                self.outbox.put_back(message)
                if isinstance(exc, aiomqtt.MqttError) and "timed out" in str(exc):
                    raise aiomqtt.MqttError(
                        f"the broker did not acknowledge a message within "
                        f"{PUBLISH_TIMEOUT_S:g} s (slow or hung broker)") from None
                raise
            finally:
                self._in_flight = None
            self.status.published += 1

    async def _receive_loop(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            topic = str(message.topic)
            payload = message.payload if isinstance(message.payload, bytes) else str(
                message.payload or "").encode()
            self._on_message(topic, payload)

    def _on_message(self, topic: str, payload: bytes) -> None:
        t = self.topics
        if topic == t.ha_status:
            if payload.strip() == ONLINE.encode():
                log.info("Home Assistant came online: re-sending discovery and states")
                self._queue_everything()
        elif t.is_config(topic) or t.is_zone_state(topic):
            if payload and topic not in self._retained and self._is_ours(topic, payload):
                log.info("removing stale retained %s", topic)
                self.outbox.put(Message(topic, b""))
        elif self._commands is not None:
            name = self._commands.command_name(topic)
            if name is not None:
                task = asyncio.create_task(self._commands.handle(name, payload))
                self._command_tasks.add(task)
                task.add_done_callback(self._command_tasks.discard)

    def _is_ours(self, topic: str, payload: bytes) -> bool:
        """A retained config under this node_id made by this program (not another tool)."""
        if not self.topics.is_config(topic):
            return True  # zone states live under our own root
        try:
            identifiers = orjson.loads(payload).get("device", {}).get("identifiers", [])
        except (orjson.JSONDecodeError, AttributeError):
            return False
        return self.discovery.device.identifier in identifiers

    async def _goodbye(self, client: aiomqtt.Client) -> None:
        with contextlib.suppress(Exception):
            await client.publish(self.topics.availability, OFFLINE, qos=1, retain=True,
                                 timeout=GOODBYE_TIMEOUT_S)

    # -- status and logs ------------------------------------------------------------------

    def _connected(self) -> None:
        st = self.status
        after = f" after {st.failures} failed attempts" if st.failures else ""
        log.info("MQTT connected to %s%s; publishing under %s/", self.settings.broker, after,
                 self.topics.root)
        st.state, st.last_error, st.failures = "connected", None, 0
        st.connects += 1
        st.connected_since = time.time()
        self._last_logged = None

    def _failed(self, state: str, message: str) -> None:
        st = self.status
        st.state, st.last_error = state, message
        st.failures += 1
        st.connected_since = None
        if message != self._last_logged:  # one line per new problem, not one per retry
            level = logging.ERROR if state in ("auth_failed", "tls_failed") else logging.WARNING
            log.log(level, "MQTT: %s; retrying with backoff up to %g s", message,
                    self.settings.reconnect_max_s)
            self._last_logged = message
        else:
            log.debug("MQTT: %s (attempt %d)", message, st.attempts)

    def health(self) -> dict[str, Any]:
        """The ``mqtt`` entry of ``/api/health``."""
        st = self.status
        retry = None if st.retry_at_s is None else max(0.0, st.retry_at_s - self._clock())
        return {
            "enabled": True,
            "state": st.state,
            "broker": self.settings.broker,
            "tls": self.settings.tls,
            "node_id": self.topics.node_id,
            "topic_root": self.topics.root,
            "connected_since": None if st.connected_since is None else round(
                st.connected_since, 3),
            "last_error": st.last_error,
            "retry_in_s": None if retry is None else round(retry, 2),
            "attempts": st.attempts,
            "connects": st.connects,
            "published": st.published,
            "replaced": self.outbox.replaced,
            "pending": self.pending,
        }

    @property
    def pending(self) -> int:
        """Messages not yet acknowledged by the broker (queued plus the one in flight)."""
        return len(self.outbox) + (self._in_flight is not None)


