"""``[[zones]]``: the zone model the config file, the environment and ``PUT /api/zones`` share.

Every message names the zone by its id (and its place in the list), the field and what to
do, because a user who drew six zones must not have to count to find the bad one.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ModelWrapValidatorHandler,
    ValidationError,
    field_validator,
    model_validator,
)

from tracking.geometry import Rig
from tracking.zones import (
    DEFAULT_HOLD_S,
    DEFAULT_MARGIN_MM,
    MAX_POINTS,
    MAX_RANGE_MM,
    Zone,
    polygon_problem,
    visible_to_rig,
)

ZONE_ID = re.compile(r"^[A-Za-z0-9_-]{1,32}$")
MAX_ZONES = 64


def _problems(exc: ValidationError) -> list[str]:
    out = []
    for err in exc.errors():
        field = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        value = err.get("input")
        shown = "" if isinstance(value, dict | list) or not field else f" = {value!r}"
        out.append(f"{field}{shown}: {msg}" if field else msg)
    return out


class ZoneConfig(BaseModel):
    """One zone as the user writes it (mm in the frame's coordinates, seconds)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str = Field(description="letters, digits, '-' and '_' (1-32); unique")
    name: str = Field("", max_length=64, description="shown on the dashboard (default: id)")
    kind: Literal["presence", "entry", "exclusion"] = Field(
        description="presence: occupied while a track is in it; entry: also a gate a track "
        "must pass before presence zones count it; exclusion: hides tracks inside it")
    points_mm: list[tuple[float, float]] = Field(
        description=f"corners [[x, y], ...] in order around the outline, 3-{MAX_POINTS}, "
        "not crossing itself")
    margin_mm: float = Field(DEFAULT_MARGIN_MM, ge=0, le=1000,
                             description="hysteresis: leave only beyond the polygon plus this")
    hold_s: float = Field(DEFAULT_HOLD_S, ge=0, le=86_400,
                          description="a track lost inside keeps the zone occupied this long")

    @model_validator(mode="wrap")
    @classmethod
    def _name_the_zone(cls, data: Any, handler: ModelWrapValidatorHandler[ZoneConfig]
                       ) -> ZoneConfig:
        """Re-raise any problem with the zone's id in front, so the message names it."""
        try:
            zone = handler(data)
        except ValidationError as exc:
            zid = data.get("id") if isinstance(data, dict) else getattr(data, "id", None)
            who = f"zone {zid!r}" if isinstance(zid, str) and zid else "zone without an id"
            raise ValueError(f"{who}: " + "; ".join(_problems(exc))) from None
        problem = polygon_problem(zone.points_mm)
        if problem:
            raise ValueError(f"zone {zone.id!r}: points_mm {problem}")
        return zone

    @field_validator("id")
    @classmethod
    def _id_is_simple(cls, value: str) -> str:
        if not ZONE_ID.match(value):
            raise ValueError("must be 1-32 letters, digits, '-' or '_'")
        return value

    @property
    def label(self) -> str:
        return self.name or self.id

    def to_zone(self) -> Zone:
        """The tracking's zone."""
        return Zone(self.id, self.label, self.kind,
                    tuple((float(x), float(y)) for x, y in self.points_mm),
                    float(self.margin_mm), float(self.hold_s))


def zones_problem(zones: Sequence[ZoneConfig], rig: Rig) -> tuple[str, str] | None:
    """The first problem of the zones as a set, as (field, message), or None.

    Duplicate ids, too many zones, and zones entirely outside what the rig's sensors can see
    (their 60 degree fields of view out to the chip's 3.5 m range).
    """
    if len(zones) > MAX_ZONES:
        return "zones", f"{len(zones)} zones; at most {MAX_ZONES} are supported"
    seen: dict[str, int] = {}
    for i, zone in enumerate(zones):
        if zone.id in seen:
            return (f"zones.{i}.id", f"zone {zone.id!r}: id used by zones {seen[zone.id]} and "
                    f"{i} (counting from 0); each zone needs its own id")
        seen[zone.id] = i
    for i, zone in enumerate(zones):
        if not visible_to_rig(zone.points_mm, rig):
            return (f"zones.{i}.points_mm",
                    f"zone {zone.id!r}: entirely outside what the sensors can see (each "
                    f"sensor's 60° field of view out to {MAX_RANGE_MM / 1000:g} m); move it "
                    "in front of the sensors")
    return None
