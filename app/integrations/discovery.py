"""Home Assistant MQTT discovery: one device per rig, its entities, as retained configs.

Only what a home automation needs becomes an entity: x, y and sigma (numbers in mm),
presence and one occupancy sensor per zone, and per-sensor diagnostics. Nothing carries
the position JSON as attributes: attributes that change twice a second would each be a
row in Home Assistant's recorder (the database bloat users of other presence sensors
complain about).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from app.integrations.topics import Topics
from app.integrations.zone_feed import ZoneState

ON, OFF = "ON", "OFF"
ONLINE, OFFLINE = "online", "offline"
SENSOR_STATES = ("starting", "ok", "retrying", "failed", "paused")
ESTIMATORS = ("best", "paper")
PRESS = "PRESS"


@dataclass(frozen=True)
class Device:
    """What Home Assistant shows on the device page."""

    node_id: str
    name: str
    sw_version: str
    configuration_url: str | None
    sensor_count: int = 2

    @property
    def identifier(self) -> str:
        return f"tof_tracker_{self.node_id}"

    def block(self) -> dict[str, Any]:
        block: dict[str, Any] = {
            "identifiers": [self.identifier],
            "name": self.name,
            "manufacturer": "tof-tracker",
            "model": f"{self.sensor_count}x VL53L7CX position tracker",
            "sw_version": self.sw_version,
        }
        if self.configuration_url:
            block["configuration_url"] = self.configuration_url
        return block


@dataclass(frozen=True)
class EntityConfig:
    """One discovery message: ``component`` (sensor, binary_sensor, ...), ``object_id``."""

    component: str
    object_id: str
    payload: dict[str, Any]


class Discovery:
    """Builds the discovery configs for one rig; pure (no I/O), so tests read it directly."""

    def __init__(self, topics: Topics, device: Device) -> None:
        self.topics = topics
        self.device = device

    def unique_id(self, object_id: str) -> str:
        """Stable across restarts: derived from ``node_id`` only."""
        return f"{self.device.identifier}_{object_id}"

    def _entity(self, component: str, object_id: str, name: str,
                **fields: Any) -> EntityConfig:
        payload: dict[str, Any] = {
            "name": name,
            "unique_id": self.unique_id(object_id),
            "device": self.device.block(),
            "origin": {"name": "tof-tracker", "sw_version": self.device.sw_version},
            "availability_topic": self.topics.availability,
            "payload_available": ONLINE,
            "payload_not_available": OFFLINE,
            "qos": 1,
        }
        payload.update(fields)
        return EntityConfig(component, object_id, payload)

    def topic(self, entity: EntityConfig) -> str:
        return self.topics.config(entity.component, entity.object_id)

    # -- the entity groups -----------------------------------------------------------------

    def position_entities(self) -> list[EntityConfig]:
        t = self.topics
        # no device_class "distance": these are coordinates (x may be negative), and Home
        # Assistant would convert a distance to inches for users of US customary units
        mm = {"unit_of_measurement": "mm", "state_class": "measurement",
              "suggested_display_precision": 0, "state_topic": t.position}
        return [
            self._entity("sensor", "x", "X", value_template="{{ value_json.x_mm }}",
                         icon="mdi:axis-x-arrow", **mm),
            self._entity("sensor", "y", "Y", value_template="{{ value_json.y_mm }}",
                         icon="mdi:axis-y-arrow", **mm),
            self._entity("sensor", "sigma", "Position uncertainty",
                         value_template="{{ value_json.sigma_mm }}", icon="mdi:target",
                         **mm),
            self._entity("binary_sensor", "presence", "Presence", state_topic=t.presence,
                         device_class="occupancy", payload_on=ON, payload_off=OFF),
        ]

    def zone_entity(self, zone: ZoneState) -> EntityConfig:
        return self._entity("binary_sensor", zone_object_id(zone.id), zone.name,
                            state_topic=self.topics.zone(zone.id), device_class="occupancy",
                            payload_on=ON, payload_off=OFF)

    def sensor_entities(self, sensor_id: str) -> list[EntityConfig]:
        topic = self.topics.sensor(sensor_id)
        diag = {"state_topic": topic, "entity_category": "diagnostic"}
        return [
            self._entity("sensor", f"{sensor_id}_state", f"Sensor {sensor_id} state",
                         value_template="{{ value_json.state }}", device_class="enum",
                         options=list(SENSOR_STATES), icon="mdi:eye-check", **diag),
            self._entity("sensor", f"{sensor_id}_frame_rate", f"Sensor {sensor_id} frame rate",
                         value_template="{{ value_json.frame_rate_hz }}",
                         unit_of_measurement="Hz", device_class="frequency",
                         state_class="measurement", suggested_display_precision=1, **diag),
            self._entity("sensor", f"{sensor_id}_errors", f"Sensor {sensor_id} errors",
                         value_template="{{ value_json.errors }}", state_class="total_increasing",
                         icon="mdi:alert-circle-outline", **diag),
        ]

    def command_entities(self) -> list[EntityConfig]:
        t = self.topics
        return [
            self._entity("switch", "pause", "Paused", command_topic=t.command("pause"),
                         state_topic=t.paused, payload_on=ON, payload_off=OFF,
                         icon="mdi:pause"),
            self._entity("button", "capture_background", "Capture background",
                         command_topic=t.command("background"), payload_press=PRESS,
                         icon="mdi:image-filter-hdr"),
            self._entity("sensor", "background", "Background capture",
                         state_topic=t.background, value_template="{{ value_json.state }}",
                         entity_category="diagnostic", icon="mdi:image-filter-hdr"),
            self._entity("select", "estimator", "Estimator",
                         command_topic=t.command("estimator"), state_topic=t.estimator,
                         options=list(ESTIMATORS), icon="mdi:function-variant"),
        ]

    def all(self, sensor_ids: Sequence[str], zones: Iterable[ZoneState],
            commands: bool) -> list[EntityConfig]:
        """Every config this rig publishes, in a stable order."""
        out = self.position_entities()
        out += [self.zone_entity(z) for z in zones]
        for sid in sensor_ids:
            out += self.sensor_entities(sid)
        if commands:
            out += self.command_entities()
        return out


def zone_object_id(zone_id: str) -> str:
    return f"zone_{zone_id}"
