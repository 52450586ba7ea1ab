"""The ``[mqtt]`` configuration section (contracts.md names), validated with the rest.

Kept apart from ``app.config`` so the publisher's knobs live next to the publisher; the
main ``Settings`` model holds one of these under ``mqtt``. ``host`` unset means MQTT off.
"""

from __future__ import annotations

import re
import socket
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, SecretStr, field_validator, model_validator

_SLUG_BAD = re.compile(r"[^a-z0-9_-]+")
_NODE_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
"""Home Assistant accepts only these characters in a discovery topic's node and object id."""


def slugify(text: str) -> str:
    """``"Kitchen Pi.local"`` -> ``"kitchen-pi-local"``: a valid MQTT/HA node id."""
    slug = _SLUG_BAD.sub("-", text.strip().lower()).strip("-_")
    return slug[:64] or "tof-tracker"


def default_node_id() -> str:
    """The host name, slugified: stable across restarts, distinct per Pi."""
    return slugify(socket.gethostname().split(".")[0])


def _check_topic_root(value: str, name: str) -> str:
    if not value or value != value.strip("/"):
        raise ValueError(f"must be a non-empty topic without a leading or trailing '/', "
                         f"e.g. {name!r}")
    if any(c in value for c in "+#\0"):
        raise ValueError("must not contain the MQTT wildcards '+' or '#'")
    return value


class MqttSettings(BaseModel):
    """Where to publish and how often; every field has a default except ``host``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    host: str | None = Field(None, description="broker host name or address; unset: MQTT off")
    port: int = Field(1883, ge=1, le=65535)
    username: str | None = None
    password: SecretStr | None = None
    tls: bool = Field(False, description="connect with TLS (usually port 8883)")
    ca_file: Path | None = Field(None, description="CA certificate (PEM) that signed the "
                                 "broker's certificate; default: the system's CAs")
    base_topic: str = "tof-tracker"
    node_id: str = Field(default_factory=default_node_id,
                         description="this rig's id in topics and Home Assistant unique_ids")
    discovery: bool = Field(True, description="publish Home Assistant discovery configs")
    discovery_prefix: str = "homeassistant"
    device_name: str | None = Field(None, description="device name shown in Home Assistant "
                                    "(default 'ToF tracker <node_id>')")
    dashboard_url: str | None = Field(None, description="the device's configuration_url "
                                      "(default http://<host name>:<port>/)")
    position_hz: float = Field(2.0, gt=0, le=60, description="most position messages a "
                               "second")
    position_min_change_mm: float = Field(20.0, ge=0, le=1000, description="a still target "
                                          "is re-published only after moving this far")
    position_heartbeat_s: float = Field(60.0, ge=1, le=86_400, description="re-publish an "
                                        "unchanged position this often")
    presence_off_delay_s: float = Field(1.0, ge=0, le=3600, description="presence turns "
                                        "OFF only after this long without a target")
    diagnostics_interval_s: float = Field(30.0, ge=1, le=86_400, description="per-sensor "
                                          "diagnostics at least this often (and on a change "
                                          "of state)")
    commands: bool = Field(False, description="accept pause, background capture and "
                           "estimator commands over MQTT")
    keepalive_s: int = Field(30, ge=5, le=3600)
    reconnect_max_s: float = Field(60.0, gt=0, le=3600, description="longest wait between "
                                   "connection attempts (doubling from 1 s)")

    @field_validator("host", "username", "dashboard_url", "device_name", mode="before")
    @classmethod
    def _blank_is_unset(cls, value: Any) -> Any:
        return None if isinstance(value, str) and not value.strip() else value

    @field_validator("password", mode="before")
    @classmethod
    def _blank_password_is_unset(cls, value: Any) -> Any:
        return None if value == "" else value

    @field_validator("base_topic")
    @classmethod
    def _base_topic_ok(cls, value: str) -> str:
        return _check_topic_root(value, "tof-tracker")

    @field_validator("discovery_prefix")
    @classmethod
    def _prefix_ok(cls, value: str) -> str:
        return _check_topic_root(value, "homeassistant")

    @field_validator("node_id")
    @classmethod
    def _node_id_ok(cls, value: str) -> str:
        if not _NODE_ID.match(value):
            raise ValueError(f"must be 1-64 letters, digits, '_' or '-' (Home Assistant's "
                             f"rule for discovery ids), e.g. {slugify(value)!r}")
        return value

    @field_validator("dashboard_url")
    @classmethod
    def _url_ok(cls, value: str | None) -> str | None:
        if value is not None and not re.match(r"^https?://[^/\s]+", value):
            raise ValueError("must be an http:// or https:// URL such as "
                             "'http://kitchen-pi:8000/'")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> MqttSettings:
        if self.password is not None and self.username is None:
            raise ValueError("password is set without username; set both or neither")
        if self.ca_file is not None and not self.tls:
            raise ValueError("ca_file is set but tls is false; set tls = true to use "
                             "it")
        if self.ca_file is not None and not self.ca_file.is_file():
            raise ValueError(f"ca_file = {str(self.ca_file)!r}: no such file; give "
                             "the PEM file of the CA that signed the broker's certificate")
        return self

    @property
    def enabled(self) -> bool:
        return self.host is not None

    @property
    def broker(self) -> str:
        """``host:port`` for logs and health."""
        return f"{self.host}:{self.port}"
