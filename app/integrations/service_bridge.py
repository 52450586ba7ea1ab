"""Wires the MQTT publisher into the service: device identity, controls, zones, health."""

from __future__ import annotations

import socket
from collections.abc import Sequence
from typing import Any

from prometheus_client import CollectorRegistry

from app import __version__
from app.config import Settings
from app.integrations.commands import Controls
from app.integrations.discovery import Device
from app.integrations.mqtt import MqttPublisher
from app.integrations.mqtt_metrics import MqttCollector
from app.integrations.zone_feed import RuntimeZones
from app.zones.service import ZoneService

WILDCARD_HOSTS = {"0.0.0.0", "::", ""}
OFF_HEALTH: dict[str, Any] = {"enabled": False, "state": "off"}
"""The ``mqtt`` entry of ``/api/health`` while ``mqtt.host`` is unset."""


def dashboard_url(settings: Settings) -> str:
    """Where Home Assistant's "Visit" link should go: the configured URL, else this host."""
    if settings.mqtt.dashboard_url:
        return settings.mqtt.dashboard_url
    host = settings.host
    if host in WILDCARD_HOSTS:
        host = socket.gethostname()
    if ":" in host:
        host = f"[{host}]"
    return f"http://{host}:{settings.port}/"


def build_publisher(settings: Settings, sensor_ids: Sequence[str], controls: Controls,
                    zones: ZoneService | None = None,
                    metrics: CollectorRegistry | None = None) -> MqttPublisher | None:
    """The service's publisher (its figures in ``metrics``), or None when MQTT is off.

    The zones' states are read with every snapshot; a zone list replaced through the API
    is published at once (even while paused, when snapshots come once a second).
    """
    mqtt = settings.mqtt
    if not mqtt.enabled:
        return None
    device = Device(node_id=mqtt.node_id,
                    name=mqtt.device_name or f"ToF tracker {mqtt.node_id}",
                    sw_version=__version__, configuration_url=dashboard_url(settings),
                    sensor_count=len(sensor_ids))
    feed = None if zones is None else RuntimeZones(zones.runtime)
    publisher = MqttPublisher(mqtt, device, sensor_ids, zones=feed, controls=controls)
    if zones is not None:
        zones.on_replaced.append(lambda _: publisher.zones_changed())
    if metrics is not None:
        metrics.register(MqttCollector(publisher))
    return publisher
