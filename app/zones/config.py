"""``[[zones]]``: the zone model the config file, the environment and ``PUT /api/zones`` share.

Problems are reported per field; the config file's messages (``app.config_problems``) and
the API's 422 name a zone by its id (``zones[sofa].points_mm``), because a user who drew six
zones must not have to count to find the bad one.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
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

    @field_validator("id")
    @classmethod
    def _id_is_simple(cls, value: str) -> str:
        if not ZONE_ID.match(value):
            raise ValueError("must be 1-32 letters, digits, '-' or '_'")
        return value

    @field_validator("points_mm")
    @classmethod
    def _simple_polygon(cls, value: list[tuple[float, float]]) -> list[tuple[float, float]]:
        problem = polygon_problem(value)
        if problem:
            raise ValueError(problem)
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
            return (f"zones.{i}.id", f"zones[{zone.id}].id: used by zones #{seen[zone.id] + 1} "
                    f"and #{i + 1}; each zone needs its own id")
        seen[zone.id] = i
    for i, zone in enumerate(zones):
        if not visible_to_rig(zone.points_mm, rig):
            return (f"zones.{i}.points_mm",
                    f"zones[{zone.id}].points_mm: entirely outside what the sensors can see "
                    f"(each sensor's 60° field of view out to {MAX_RANGE_MM / 1000:g} m); "
                    "move it in front of the sensors")
    return None
