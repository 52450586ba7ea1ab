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
from contextvars import ContextVar
from dataclasses import dataclass
from importlib import resources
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
from pydantic_settings import (
    BaseSettings,
    EnvSettingsSource,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
)

from app.config_problems import readable_problems
from app.history.config import HistoryConfig
from app.integrations.mqtt_settings import MqttSettings
from app.zones.config import ZoneConfig, zones_problem
from drivers.registers import FREQ_LIMITS_HZ
from tracking.geometry import Rig, SensorPose

ENV_PREFIX = "TOF_TRACKER_"
DEFAULT_CONFIG_PATHS = (Path("tof-tracker.toml"), Path("/etc/tof-tracker/config.toml"))
EXAMPLE_CONFIG = "tof-tracker.example.toml"
"""The commented example, package data of ``app`` (``tof-tracker config init`` writes it)."""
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
    mirrored: bool = Field(
        False, strict=True, description="the chip's zone columns run the other way, as "
        "with a mirrored image; applied before roll_deg (roll_deg = 180 with mirrored = "
        "true: its rows run the other way)")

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
                          self.yaw_deg, self.pitch_deg, self.roll_deg, self.mirrored)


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
    estimator: Literal["paper", "paper-program", "best"] = "best"
    distance_model: Literal["axial", "radial"] = "axial"
    sim_physics: Literal["fitted", "ideal"] = Field(
        "ideal", description="serve --sim: the simulated rig's physics, ideal (what the best "
        "estimator assumes; the demo's default until best learns the rig) or fitted to the "
        "paper's measurements (docs/validation.md)")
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
    recordings_max_mb: float = Field(1000.0, gt=0, le=1_000_000,
                                     description="disk the service's recordings may use in "
                                     "<data_dir>/recordings; a recording stops at the limit")
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    log_format: Literal["text", "json"] = "text"
    mqtt: MqttSettings = Field(default_factory=MqttSettings,
                               description="MQTT publisher and Home Assistant discovery "
                               "(docs/mqtt.md); off while mqtt.host is unset")
    zones: list[ZoneConfig] = Field(default_factory=list, description="[[zones]]: polygons "
                                    "on the floor plan (PUT /api/zones changes them live)")
    history: HistoryConfig = Field(default_factory=HistoryConfig)

    @classmethod
    def settings_customise_sources(cls, settings_cls: type[BaseSettings],
                                   init_settings: PydanticBaseSettingsSource,
                                   env_settings: PydanticBaseSettingsSource,
                                   dotenv_settings: PydanticBaseSettingsSource,
                                   file_secret_settings: PydanticBaseSettingsSource
                                   ) -> tuple[PydanticBaseSettingsSource, ...]:
        """Validate exactly the values given: :func:`load_settings` merges the environment
        itself (so it knows each value's source), and ``config check FILE`` checks the file
        alone, whatever ``TOF_TRACKER_*`` variables are set."""
        return (init_settings,)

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
        if not _CHECK_CONSISTENCY.get():
            return self
        problems = consistency_problems(self)
        if problems:  # one line each: all of them are reported, not only the first
            raise ValueError("\n".join(problems))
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


_CHECK_CONSISTENCY: ContextVar[bool] = ContextVar("check_consistency", default=True)
"""False while :func:`_problems_between_the_rest` validates the fields only.

A context variable, not pydantic's validation context: BaseSettings validates through its
own ``__init__``, which does not pass that context on.
"""


def consistency_problems(s: Settings, unusable: frozenset[str] = frozenset(),
                         sensor_count: int | None = None) -> list[str]:
    """Problems between settings that are each valid on their own, one line each.

    ``unusable`` names settings that failed their own validation: checks involving them are
    skipped, so that a default standing in for a bad value cannot raise a false alarm.
    ``sensor_count`` is the number of ``[[sensors]]`` given, when some were left out of ``s``
    for their own errors.
    """
    problems: list[str] = []

    def usable(*names: str) -> bool:
        return not unusable.intersection(names)

    if usable("resolution", "ranging_hz"):
        low, high = RANGING_HZ_LIMITS[s.resolution]
        if not low <= s.ranging_hz <= high:
            grid = "4x4" if s.resolution == 16 else "8x8"
            problems.append(f"ranging_hz = {s.ranging_hz}: at resolution {s.resolution} "
                            f"({grid}) the chip allows {low}-{high} Hz")
    sensor_problems: list[str] = []
    if usable("sensors"):
        sensor_problems = _sensor_problems(s.sensors, len(s.sensors) if sensor_count is None
                                           else sensor_count)
        problems += sensor_problems
    if usable("port", "viser_port") and s.port == s.viser_port:
        problems.append(f"viser_port = {s.viser_port}: must differ from port")
    if usable("ranging_hz", "integration_time_ms") and s.ranging_hz > 0 and \
            1000 / s.ranging_hz < s.integration_time_ms:
        problems.append(f"integration_time_ms = {s.integration_time_ms}: longer than one frame "
                        f"at {s.ranging_hz} Hz ({1000 / s.ranging_hz:.0f} ms)")
    if s.zones and usable("zones", "sensors") and not sensor_problems:  # needs a sound rig
        zone_problem = zones_problem(s.zones, s.rig())
        if zone_problem is not None:
            problems.append(zone_problem[1])
    return problems


def _sensor_problems(sensors: list[SensorConfig], count: int) -> list[str]:
    """Ids, shared buses and LPn lines: what makes a set of sensors unusable together."""
    problems = []
    ids = [s.id for s in sensors]
    for dupe in sorted({i for i in ids if ids.count(i) > 1}):
        problems.append(f"sensors: id {dupe!r} is used twice; each sensor needs its own id")
    for bus in sorted({s.bus for s in sensors}):
        group = [s for s in sensors if s.bus == bus]
        if len(group) < 2:
            continue
        addrs = [s.address for s in group]
        for dup in sorted({a for a in addrs if addrs.count(a) > 1}):
            names = [s.id for s in group if s.address == dup]
            problems.append(
                f"sensors: {names[0]!r} and {names[1]!r} share bus {bus} address 0x{dup:02x}; "
                "give each sensor on a shared bus its own address (one may keep 0x29), or "
                "put them on separate buses")
        no_lpn = [s.id for s in group if s.lpn_gpio is None]
        if no_lpn:
            who = " and ".join(repr(i) for i in no_lpn)
            verb = "shares" if len(no_lpn) == 1 else "share"
            has = "has" if len(no_lpn) == 1 else "have"
            problems.append(
                f"sensors: {who} {verb} bus {bus} but {has} no lpn_gpio; every chip answers "
                "at 0x29 after power-up, so each sensor on a shared bus needs an LPn line to "
                "be moved to its address (or give each sensor its own bus)")
    pins = [(s.gpio_chip, s.lpn_gpio) for s in sensors if s.lpn_gpio is not None]
    for chip, pin in sorted({p for p in pins if pins.count(p) > 1}, key=str):
        problems.append(f"sensors: lpn_gpio {pin} on {chip} is used twice; each sensor needs "
                        "its own LPn line")
    if not 1 <= count <= 4:
        problems.append(f"sensors: {count} configured, 1 to 4 are supported")
    return problems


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


def searched_config_paths() -> list[Path]:
    """Where :func:`find_config_file` looks without ``--config``, in order (absolute)."""
    env = os.environ.get(ENV_PREFIX + "CONFIG")
    if env:
        return [Path(env).absolute()]
    return [p.absolute() for p in DEFAULT_CONFIG_PATHS]


def example_config() -> str:
    """The commented example configuration shipped with the package (``config init``)."""
    return (resources.files("app") / EXAMPLE_CONFIG).read_text(encoding="utf-8")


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


def _apply_baseline(merged: dict[str, Any], sources: Mapping[str, str]) -> list[str]:
    """``baseline_mm`` places the default right sensor; explicit sensors must agree with it.

    Returns the problem (if any) rather than raising, so it is reported with all others.
    """
    if "baseline_mm" not in merged:
        return []
    try:
        base = float(merged["baseline_mm"])
    except (TypeError, ValueError):
        return []  # field validation reports the bad value with its name
    if not 0 < base <= 10_000:
        return []
    if "sensors" not in merged:
        merged["sensors"] = [s.model_dump() for s in paper_sensors(base)]
        return []
    sensors = merged["sensors"]
    if isinstance(sensors, list) and len(sensors) >= 2 and all(isinstance(s, dict)
                                                               for s in sensors[:2]):
        a, b = sensors[0], sensors[1]
        try:
            dx = float(b.get("x_mm", 0.0)) - float(a.get("x_mm", 0.0))
            dy = float(b.get("y_mm", 0.0)) - float(a.get("y_mm", 0.0))
        except (TypeError, ValueError):
            return []
        apart = (dx * dx + dy * dy) ** 0.5
        if abs(apart - base) > 1.0:
            origin = sources.get("baseline_mm")
            where = f" (from {origin})" if origin else ""
            return [f"baseline_mm = {base:g}{where} disagrees with the sensors, which are "
                    f"{apart:.0f} mm apart; set one of them, not both"]
    return []


def format_validation_error(exc: ValidationError, sources: Mapping[str, str],
                            data: Any = None) -> list[str]:
    """One line per problem: where (``sensors[right].address``), the value as the file
    writes it, what is allowed, and which source it came from."""
    return readable_problems(exc.errors(), data, Settings, sources)


def _unusable(errors: list[Any]) -> tuple[set[str], set[int]]:
    """The top-level settings and the ``[[sensors]]`` entries that failed on their own."""
    keys: set[str] = set()
    sensors: set[int] = set()
    for err in errors:
        loc = err["loc"]
        if not loc:
            continue
        if loc[0] == "sensors" and len(loc) >= 2 and isinstance(loc[1], int):
            sensors.add(loc[1])
        else:
            keys.add(str(loc[0]))
    return keys, sensors


def _problems_between_the_rest(merged: Mapping[str, Any], errors: list[Any]) -> list[str]:
    """The cross-setting problems among the values that passed their own checks.

    pydantic runs the model-level checks only once every field is valid, which would report
    a file's problems in rounds. Here the failed values are left out (defaults stand in)
    and the checks that involve none of them run now.
    """
    keys, bad_sensors = _unusable(errors)
    if not keys and not bad_sensors:
        return []
    rest = {k: v for k, v in merged.items() if k not in keys}
    count = None
    if bad_sensors and isinstance(rest.get("sensors"), list):
        count = len(rest["sensors"])
        rest["sensors"] = [s for i, s in enumerate(rest["sensors"]) if i not in bad_sensors]
        if not rest["sensors"]:
            keys.add("sensors")
            del rest["sensors"]
    token = _CHECK_CONSISTENCY.set(False)
    try:
        partial = Settings.model_validate(rest)
    except ValidationError:
        return []
    finally:
        _CHECK_CONSISTENCY.reset(token)
    return consistency_problems(partial, frozenset(keys), count)


def _validate(merged: dict[str, Any], sources: Mapping[str, str]) -> Settings:
    """Validate merged values, or raise ConfigError listing every problem at once."""
    problems = _apply_baseline(merged, sources)
    try:
        settings = Settings.model_validate(merged)
    except ValidationError as exc:
        errors = exc.errors()
        problems += format_validation_error(exc, sources, merged)
        problems += _problems_between_the_rest(merged, errors)
        raise ConfigError(problems) from None
    if problems:
        raise ConfigError(problems)
    return settings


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
    settings = _validate(merged, sources)
    full = {name: sources.get(name, "default") for name in Settings.model_fields}
    full.update({k: v for k, v in sources.items() if "." in k})
    if "baseline_mm" in sources and "sensors" not in sources:
        full["sensors"] = "default (right sensor placed at baseline_mm)"
    return LoadedSettings(settings=settings, sources=full, config_file=path)


def _bare_settings(**values: Any) -> Settings:
    """Settings from keyword values only: no environment, no files (tests, replays)."""
    return load_settings(values, use_env=False, search_default_files=False).settings


def validate_config_file(path: Path) -> Settings:
    """Validate one TOML file on its own (``tof-tracker config check``).

    Every problem is reported at once, each line starting with the file's name.
    """
    values = read_toml(path)
    try:
        return _validate(dict(values), {})
    except ConfigError as exc:
        raise ConfigError([f"{path}: {problem}" for problem in exc.problems]) from None
