"""``GET /api/replay`` and ``PUT /api/replay``: where a replay is, and pause/seek/speed."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request
from pydantic import BaseModel, ConfigDict, Field

from app.replay.control import MAX_SPEED, MIN_SPEED, ReplayControl
from app.service.control import ControlError
from app.web.auth import require_token
from app.web.errors import control_error, error_responses

router = APIRouter(tags=["replay"])


class ReplayOut(BaseModel):
    file: str = Field(description="the recording being played")
    position_s: float = Field(description="recording seconds (since its first frame) of the "
                              "newest frame played")
    duration_s: float = Field(description="one pass over the recording, s")
    speed: float = Field(description="1 = as recorded")
    paused: bool
    loop: bool = Field(description="starts again at the end (serve --loop)")
    ended: bool = Field(description="played to its end (no --loop); a seek plays on")


class ReplayPatch(BaseModel):
    """Any of the three; omitted keys keep their value."""

    model_config = ConfigDict(extra="forbid", strict=True)  # false is not 0 s
    paused: bool | None = None
    speed: float | None = Field(None, ge=MIN_SPEED, le=MAX_SPEED,
                                description=f"{MIN_SPEED:g}-{MAX_SPEED:g} x the recorded pace")
    position_s: float | None = Field(None, ge=0, description="seek: play from this many "
                                     "recording seconds on (0 to duration_s)")


def _control(request: Request) -> ReplayControl:
    control: ReplayControl = request.app.state.service.replay
    return control


@router.get("/api/replay", response_model=ReplayOut, operation_id="getReplay",
            responses=error_responses(409))
async def get_replay(request: Request) -> Any:
    """The replay's place, pace and pause state (409 when the service is not replaying)."""
    try:
        return _control(request).state()
    except ControlError as exc:
        return control_error(exc)


@router.put("/api/replay", response_model=ReplayOut, operation_id="updateReplay",
            dependencies=[Depends(require_token)], responses=error_responses(401, 409, 422))
async def put_replay(request: Request, patch: ReplayPatch) -> Any:
    """Pause or resume, change the speed, seek; answers with the new state."""
    try:
        return await _control(request).update(patch.model_dump())
    except ControlError as exc:
        return control_error(exc)
