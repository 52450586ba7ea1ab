"""The one configuration model, loaded once at the edge and frozen afterwards.

Sources, highest precedence first: CLI flags, environment (``TOF_TRACKER_...``), a TOML file
(``--config FILE``, else ``./tof-tracker.toml``, else ``/etc/tof-tracker/config.toml``),
then defaults that describe the paper's rig. :func:`load_settings` also records where each
value came from, so ``tof-tracker config show`` can say why a value is what it is.
"""

from __future__ import annotations

import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SecretStr,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_settings import BaseSettings, EnvSettingsSource, SettingsConfigDict

from app.integrations.mqtt_settings import MqttSettings
from drivers.registers import FREQ_LIMITS_HZ
from tracking.geometry import Rig, SensorPose

ENV_PREFIX = "TOF_TRACKER_"
DEFAULT_CONFIG_PATHS = (Path("tof-tracker.toml"), Path("/etc/tof-tracker/config.toml"))
RANGING_HZ_LIMITS = FREQ_LIMITS_HZ
"""Ranging frequency the chip allows per zone count (ST user manual; defined by the driver)."""

_ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,32}$")


class ConfigError(Exception):
    """Invalid configuration: one line per problem, each naming field, value and what is allowed."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = problems
        super().__init__("; ".join(problems))


class SensorConfig(BaseModel):
    """One VL53L7CX: where it is on the I2C bus and where it sits on the rig."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str
    bus: int = Field(1, ge=0, le=255, description="I2C bus number: /dev/i2c-<bus>")
    address: int = Field(0x29, description="7-bit I2C address, 0x08-0x77")
    lpn_gpio: int | None = Field(
        None, ge=0, le=511, description="GPIO line driving this sensor's LPn pin (optional)"
    )
    gpio_chip: str = Field("/dev/gpiochip0", description="GPIO chip holding lpn_gpio")
    x_mm: float = 0.0
    y_mm: float = 0.0
    z_mm: float = 0.0
    yaw_deg: float = Field(45.0, ge=-360, le=360)
    pitch_deg: float = Field(0.0, ge=-90, le=90)
    roll_deg: float = Field(0.0, ge=-180, le=180)

    @field_validator("id")
    @classmethod
    def _id_is_simple(cls, value: str) -> str:
        if not _ID_PATTERN.match(value):
            raise ValueError("must be 1-32 letters, digits, '_' or '-'")
        return value

    @field_validator("address", mode="before")
    @classmethod
    def _address_in_range(cls, value: Any) -> int:
        if isinstance(value, str):
            try:
                value = int(value, 0)
            except ValueError:
                raise ValueError("must be an integer such as 0x29") from None
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError("must be an integer such as 0x29")
        if not 0x08 <= value <= 0x77:
            raise ValueError("must be a 7-bit address from 0x08 to 0x77")
        return value

    def pose(self) -> SensorPose:
        """This sensor's pose for the tracking."""
        return SensorPose(self.id, self.x_mm, self.y_mm, self.z_mm,
                          self.yaw_deg, self.pitch_deg, self.roll_deg)


def paper_sensors(baseline_mm: float = 940.0) -> list[SensorConfig]:
    """The paper's two sensors: one per bus (1 and 0), both at 0x29, facing into the frame."""
    return [
        SensorConfig(id="left", bus=1, x_mm=0.0, yaw_deg=45.0),
        SensorConfig(id="right", bus=0, x_mm=baseline_mm, yaw_deg=135.0),
    ]


class Settings(BaseSettings):
    """Everything the service, the CLI and the tracking read from the user."""

    model_config = SettingsConfigDict(
        env_prefix=ENV_PREFIX, extra="forbid", frozen=True, env_nested_delimiter="__"
    )

    sensors: list[SensorConfig] = Field(default_factory=paper_sensors)
    baseline_mm: float = Field(940.0, gt=0, le=10_000,
                               description="distance between the two sensors' optical centres")
    target_radius_mm: float = Field(50.0, ge=1, le=1000,
                                    description="cylinder radius; positions are its axis")
    resolution: Literal[16, 64] = 16
    ranging_hz: int = Field(15, description="1-60 at 4x4 (16 zones), 1-15 at 8x8 (64 zones)")
    integration_time_ms: int = Field(10, ge=2, le=1000)
    estimator: Literal["paper", "best"] = "best"
    distance_model: Literal["axial", "radial"] = "axial"
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    viser_port: int = Field(8080, ge=1, le=65535)
    enable_3d: bool = True
    scene3d_max_hz: float = Field(30.0, gt=0, le=60)
    auth_token: SecretStr | None = None
    allowed_origins: list[str] = Field(default_factory=list)
    max_ws_clients: int = Field(256, ge=1, le=10_000)
    firmware_path: Path | None = None
    calibration_path: Path | None = None
    data_dir: Path | None = Field(None, description="state (background model, firmware); "
                                  "default ~/.local/share/tof-tracker")
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    log_format: Literal["text", "json"] = "text"
    mqtt: MqttSettings = Field(default_factory=MqttSettings,
                               description="MQTT publisher and Home Assistant discovery "
                               "(docs/mqtt.md); off while mqtt.host is unset")

    @field_validator("resolution", mode="before")
    @classmethod
    def _resolution_is_zone_count(cls, value: Any) -> Any:
        if isinstance(value, str) and value.strip() in {"4x4", "8x8"}:
            return 16 if value.strip() == "4x4" else 64
        if isinstance(value, str) and value.strip().isdigit():
            value = int(value)
        if value not in (16, 64):
            raise ValueError("must be 16 (4x4) or 64 (8x8)")
        return value

    @field_validator("auth_token", mode="before")
    @classmethod
    def _empty_token_is_none(cls, value: Any) -> Any:
        return None if value == "" else value

    @model_validator(mode="after")
    def _consistent(self) -> Settings:
        low, high = RANGING_HZ_LIMITS[self.resolution]
        if not low <= self.ranging_hz <= high:
            grid = "4x4" if self.resolution == 16 else "8x8"
            raise ValueError(
                f"ranging_hz = {self.ranging_hz}: at resolution {self.resolution} ({grid}) "
                f"the chip allows {low}-{high} Hz"
            )
        ids = [s.id for s in self.sensors]
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        if dupes:
            raise ValueError(f"sensors: id {dupes[0]!r} is used twice; each sensor needs its "
                             "own id")
        for bus in sorted({s.bus for s in self.sensors}):
            group = [s for s in self.sensors if s.bus == bus]
            if len(group) < 2:
                continue
            addrs = [s.address for s in group]
            dup = next((a for a in addrs if addrs.count(a) > 1), None)
            if dup is not None:
                names = [s.id for s in group if s.address == dup]
                raise ValueError(
                    f"sensors: {names[0]!r} and {names[1]!r} share bus {bus} address "
                    f"0x{dup:02x}; give each sensor on a shared bus its own address (one may "
                    "keep 0x29), or put them on separate buses")
            no_lpn = [s.id for s in group if s.lpn_gpio is None]
            if no_lpn:
                raise ValueError(
                    f"sensors: {no_lpn[0]!r} shares bus {bus} but has no lpn_gpio; every chip "
                    "answers at 0x29 after power-up, so each sensor on a shared bus needs an "
                    "LPn line to be moved to its address (or give each sensor its own bus)")
        pins = [(s.gpio_chip, s.lpn_gpio) for s in self.sensors if s.lpn_gpio is not None]
        pin_dup = next((p for p in pins if pins.count(p) > 1), None)
        if pin_dup is not None:
            raise ValueError(f"sensors: lpn_gpio {pin_dup[1]} on {pin_dup[0]} is used twice; "
                             "each sensor needs its own LPn line")
        if not 1 <= len(self.sensors) <= 4:
            raise ValueError(f"sensors: {len(self.sensors)} configured, 1 to 4 are supported")
        if self.port == self.viser_port:
            raise ValueError(f"viser_port = {self.viser_port}: must differ from port")
        if 1000 / self.ranging_hz < self.integration_time_ms:
            raise ValueError(
                f"integration_time_ms = {self.integration_time_ms}: longer than one frame at "
                f"{self.ranging_hz} Hz ({1000 / self.ranging_hz:.0f} ms)"
            )
        return self

    def rig(self) -> Rig:
        """The tracking's view of the hardware."""
        return Rig(sensors=tuple(s.pose() for s in self.sensors), resolution=self.resolution,
                   target_radius_mm=self.target_radius_mm, distance_model=self.distance_model)

    def state_dir(self) -> Path:
        """Where the service keeps what it learns (background model, imported firmware)."""
        if self.data_dir is not None:
            return self.data_dir
        base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
        return Path(base) / "tof-tracker"

    def public_dict(self) -> dict[str, Any]:
        """The configuration as plain data, the token masked (for APIs and ``config show``)."""
        data = self.model_dump(mode="json")
        if self.auth_token is not None:
            data["auth_token"] = "***"
        if self.mqtt.password is not None:
            data["mqtt"]["password"] = "***"
        return data


@dataclass(frozen=True)
class LoadedSettings:
    """Validated settings plus where each top-level value came from."""

    settings: Settings
    sources: dict[str, str]
    config_file: Path | None

    @property
    def sensors_configured(self) -> bool:
        """True when the user named sensors (so serve must never fall back to simulation)."""
        return self.sources.get("sensors", "default") != "default"


def find_config_file(explicit: Path | None) -> Path | None:
    """The TOML file to read: the explicit one (must exist), else the first default found."""
    if explicit is not None:
        if not explicit.is_file():
            raise ConfigError([f"--config {explicit}: no such file; pass an existing TOML file"])
        return explicit
    env = os.environ.get(ENV_PREFIX + "CONFIG")
    if env:
        return find_config_file(Path(env))
    for candidate in DEFAULT_CONFIG_PATHS:
        if candidate.is_file():
            return candidate
    return None


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a config file, turning syntax errors into a ConfigError with the position."""
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{path}: not valid TOML: {exc}"]) from None
    except OSError as exc:
        raise ConfigError([f"{path}: cannot read: {exc.strerror}"]) from None


def _env_values() -> dict[str, Any]:
    source = EnvSettingsSource(Settings, env_prefix=ENV_PREFIX, env_nested_delimiter="__",
                               case_sensitive=False)
    try:
        values = source()
    except Exception as exc:  # pydantic-settings raises SettingsError on bad JSON
        raise ConfigError([f"environment: {exc}"]) from None
    return {k: v for k, v in values.items() if k != "config"}


def _apply_baseline(merged: dict[str, Any], sources: dict[str, str]) -> None:
    """``baseline_mm`` places the default right sensor; explicit sensors must agree with it."""
    if "baseline_mm" not in merged:
        return
    try:
        base = float(merged["baseline_mm"])
    except (TypeError, ValueError):
        return  # field validation reports the bad value with its name
    if not 0 < base <= 10_000:
        return
    if "sensors" not in merged:
        merged["sensors"] = [s.model_dump() for s in paper_sensors(base)]
        return
    sensors = merged["sensors"]
    if isinstance(sensors, list) and len(sensors) >= 2 and all(isinstance(s, dict)
                                                               for s in sensors[:2]):
        a, b = sensors[0], sensors[1]
        try:
            dx = float(b.get("x_mm", 0.0)) - float(a.get("x_mm", 0.0))
            dy = float(b.get("y_mm", 0.0)) - float(a.get("y_mm", 0.0))
        except (TypeError, ValueError):
            return
        apart = (dx * dx + dy * dy) ** 0.5
        if abs(apart - base) > 1.0:
            raise ConfigError([
                f"baseline_mm = {base:g} (from {sources.get('baseline_mm')}) disagrees with the "
                f"sensors, which are {apart:.0f} mm apart; set one of them, not both"
            ])


def format_validation_error(exc: ValidationError, sources: Mapping[str, str]) -> list[str]:
    """One line per problem: field, offending value, what is allowed, and its source."""
    problems = []
    for err in exc.errors():
        loc = [str(p) for p in err["loc"]]
        field = ".".join(loc) if loc else ""
        msg = err["msg"].removeprefix("Value error, ")
        top = loc[0] if loc else ""
        origin = sources.get(".".join(loc[:2])) or sources.get(top)  # [mqtt] host: its own
        where = f" (from {origin})" if origin and origin != "default" else ""
        if err["type"] == "extra_forbidden":
            problems.append(f"{field}: unknown setting{where}; see tof-tracker.example.toml "
                            "for the valid names")
            continue
        if not field:  # model-level checks already name their field
            problems.append(msg)
            continue
        value = err.get("input")
        shown = "" if isinstance(value, dict | list) else f" = {value!r}"
        problems.append(f"{field}{shown}: {msg}{where}")
    return problems


def load_settings(
    cli: Mapping[str, Any] | None = None,
    config_file: Path | None = None,
    use_env: bool = True,
    search_default_files: bool = True,
) -> LoadedSettings:
    """Merge CLI flags, environment, TOML and defaults; validate once; record each source.

    Raises :class:`ConfigError` with readable lines instead of a traceback.
    """
    path = find_config_file(config_file) if (config_file or search_default_files) else None
    layers: list[tuple[str, dict[str, Any]]] = []
    if path is not None:
        layers.append((str(path), read_toml(path)))
    if use_env:
        layers.append(("environment", _env_values()))
    if cli:
        layers.append(("command line", {k: v for k, v in cli.items() if v is not None}))
    merged: dict[str, Any] = {}
    sources: dict[str, str] = {}
    for name, values in layers:
        for key, value in values.items():
            if isinstance(value, dict) and isinstance(merged.get(key), dict):
                # a table such as [mqtt]: TOF_TRACKER_MQTT__PORT overrides the file's port
                # and keeps its host
                merged[key] = {**merged[key], **value}
            else:
                merged[key] = value
            sources[key] = name
            if isinstance(value, dict):
                sources.update({f"{key}.{sub}": name for sub in value})
    _apply_baseline(merged, sources)
    try:
        settings = Settings.model_validate(merged)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, sources)) from None
    full = {name: sources.get(name, "default") for name in Settings.model_fields}
    full.update({k: v for k, v in sources.items() if "." in k})
    if "baseline_mm" in sources and "sensors" not in sources:
        full["sensors"] = "default (right sensor placed at baseline_mm)"
    return LoadedSettings(settings=settings, sources=full, config_file=path)


def _bare_settings(**values: Any) -> Settings:
    """Settings from keyword values only: no environment, no files (tests, replays)."""
    return load_settings(values, use_env=False, search_default_files=False).settings


def validate_config_file(path: Path) -> Settings:
    """Validate one TOML file on its own (``tof-tracker config check``)."""
    values = read_toml(path)
    sources = dict.fromkeys(values, str(path))
    merged = dict(values)
    _apply_baseline(merged, sources)
    try:
        return Settings.model_validate(merged)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, sources)) from None
