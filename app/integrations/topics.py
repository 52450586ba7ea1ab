"""Every MQTT topic the rig uses, derived in one place from ``[mqtt]`` (contracts.md names).

State topics live under ``<base_topic>/<node_id>/``; Home Assistant discovery configs under
``<discovery_prefix>/<component>/<node_id>/<object_id>/config``.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.integrations.mqtt_settings import MqttSettings

COMMANDS = ("pause", "background", "estimator")
"""Command names accepted on ``<root>/command/<name>`` when ``mqtt.commands`` is on."""


@dataclass(frozen=True)
class Topics:
    """Topic names for one rig (one ``node_id``)."""

    base_topic: str
    node_id: str
    discovery_prefix: str

    @classmethod
    def from_settings(cls, settings: MqttSettings) -> Topics:
        return cls(settings.base_topic, settings.node_id, settings.discovery_prefix)

    @property
    def root(self) -> str:
        return f"{self.base_topic}/{self.node_id}"

    @property
    def availability(self) -> str:
        return f"{self.root}/availability"

    @property
    def position(self) -> str:
        return f"{self.root}/position"

    @property
    def presence(self) -> str:
        return f"{self.root}/presence"

    def zone(self, zone_id: str) -> str:
        return f"{self.root}/zone/{zone_id}"

    @property
    def zones_filter(self) -> str:
        return f"{self.root}/zone/+"

    def sensor(self, sensor_id: str) -> str:
        return f"{self.root}/sensor/{sensor_id}"

    # -- commands and their answers -------------------------------------------------------

    def command(self, name: str) -> str:
        return f"{self.root}/command/{name}"

    @property
    def commands_filter(self) -> str:
        return f"{self.root}/command/+"

    @property
    def paused(self) -> str:
        return f"{self.root}/paused"

    @property
    def estimator(self) -> str:
        return f"{self.root}/estimator"

    @property
    def background(self) -> str:
        return f"{self.root}/background"

    @property
    def command_result(self) -> str:
        return f"{self.root}/command_result"

    # -- Home Assistant ----------------------------------------------------------------

    def config(self, component: str, object_id: str) -> str:
        return f"{self.discovery_prefix}/{component}/{self.node_id}/{object_id}/config"

    @property
    def configs_filter(self) -> str:
        """This node's discovery configs, to find retained ones it no longer publishes."""
        return f"{self.discovery_prefix}/+/{self.node_id}/+/config"

    @property
    def ha_status(self) -> str:
        """Home Assistant's birth/last-will topic: ``online`` means re-send discovery."""
        return f"{self.discovery_prefix}/status"

    def is_config(self, topic: str) -> bool:
        parts = topic.split("/")
        prefix = self.discovery_prefix.split("/")
        n = len(prefix)
        return (len(parts) == n + 4 and parts[:n] == prefix and parts[n + 1] == self.node_id
                and parts[-1] == "config")

    def is_zone_state(self, topic: str) -> bool:
        return topic.startswith(f"{self.root}/zone/") and topic.count("/") == self.root.count(
            "/") + 2
