"""``GET /api/zones`` (zones and their live state) and ``PUT /api/zones`` (replace them)."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Depends, Request
from pydantic import BaseModel, ConfigDict, Field

from app.service.control import ControlError
from app.web import serialize
from app.web.auth import require_token
from app.web.errors import control_error, error_responses
from app.zones.config import MAX_ZONES, ZoneConfig

router = APIRouter(tags=["zones"])


class ZoneOut(BaseModel):
    """A zone as configured plus its state now."""

    id: str
    name: str
    kind: Literal["presence", "entry", "exclusion"]
    points_mm: list[tuple[float, float]]
    margin_mm: float
    hold_s: float
    occupied: bool = Field(description="true while the state is occupied or held")
    state: Literal["empty", "occupied", "held"] = Field(
        description="held: every track in it was lost inside less than hold_s ago")
    tracks: list[int] = Field(description="tracks seen inside now")
    held: list[int] = Field(description="tracks lost inside, still counted (hold_s)")
    waiting: list[int] = Field(description="tracks inside a presence zone that have not "
                               "passed an entry zone, so do not count")
    suppressed: list[int] = Field(description="exclusion zones: tracks hidden by this zone")
    since: float | None = Field(description="Unix time of the last change, s")
    reason: str = Field(description="why the zone is in this state")


class ZonesOut(BaseModel):
    zones: list[ZoneOut]
    source: Literal["config", "saved", "api"] = Field(
        description="config: [[zones]] of the config file; saved: saved from the dashboard "
        "(state dir zones.json); api: replaced by PUT since the start")
    saved_at: float | None = Field(description="Unix time the running zones were saved")
    entry_gating: bool = Field(description="true when an entry zone exists: presence zones "
                               "then count only tracks that passed one")


class ZonesIn(BaseModel):
    """The complete new set of zones (replaces all of them; [] removes every zone)."""

    model_config = ConfigDict(extra="forbid")

    zones: list[ZoneConfig] = Field(max_length=MAX_ZONES)


def zones_body(svc: Any) -> dict[str, Any]:
    runtime = svc.zones.runtime
    configs = {z.id: z for z in runtime.configs}
    return {
        "zones": [serialize.zone_full(s, configs[s.zone_id]) for s in runtime.states],
        "source": runtime.source,
        "saved_at": runtime.saved_at,
        "entry_gating": any(z.kind == "entry" for z in runtime.configs),
    }


@router.get("/api/zones", response_model=ZonesOut, operation_id="listZones")
async def get_zones(request: Request) -> Any:
    """Every zone with its live state and the reason of its last change."""
    return zones_body(request.app.state.service)


@router.put("/api/zones", response_model=ZonesOut, operation_id="replaceZones",
            dependencies=[Depends(require_token)],
            responses=error_responses(401, 413, 422, 503))
async def put_zones(request: Request, body: ZonesIn) -> Any:
    """Replace every zone: validated (422 names the zone and field), saved to the state
    directory, then applied at once; on any error the running zones stay as they were.
    A zone whose outline and kind are unchanged keeps its state."""
    svc = request.app.state.service
    try:
        await svc.zones.replace(list(body.zones), svc.acquisition.rig)
    except ControlError as exc:
        return control_error(exc)
    return zones_body(svc)
