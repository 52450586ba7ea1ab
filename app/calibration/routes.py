"""``/api/calibration``: the wizard's session, its capture and fit jobs, apply and undo."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request
from pydantic import BaseModel, ConfigDict, Field

from app.calibration.control import CalibrationControl
from app.calibration.session import Spot
from app.jobs.calibration import CAPTURE, FIT, capture_pairs
from app.jobs.routes import job_accepted_responses, start_job
from app.jobs.schemas import JobOut
from app.service.control import ControlError
from app.web.auth import require_token
from app.web.errors import control_error, error_responses

router = APIRouter(tags=["calibration"])


class SpotIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    label: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9][A-Za-z0-9 _-]*$")
    x_mm: float = Field(ge=-5000, le=5000)
    y_mm: float = Field(ge=-5000, le=5000)


class SessionIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    spots: list[SpotIn] | None = Field(None, min_length=3, max_length=20, description=(
        "where the target will be put (default: five spots spread over the frame)"))


class CaptureIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    spot: str | None = Field(None, max_length=32, description="a spot's label; null: the "
                             "empty frame (no target), which teaches the background")


class ApplyIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    fit_id: str = Field(max_length=64, description="the fit job's result.fit_id")


class SpotOut(BaseModel):
    label: str
    x_mm: float
    y_mm: float
    pairs: int = Field(description="frame pairs captured there (0: not yet)")


class SessionOut(BaseModel):
    id: str
    started: float
    spots: list[SpotOut]
    empty_pairs: int = Field(description="frame pairs of the empty frame captured")
    ready: bool = Field(description="enough spots captured to fit")
    missing: str | None = Field(description="what is missing before a fit, in words")
    fit: dict[str, Any] | None = Field(description="the last fit job's result (see "
                                       "docs/api.md); null when none or out of date")


class AppliedOut(BaseModel):
    source: str = Field(description="none, start (--calibration / calibration_path) or "
                        "dashboard (applied here; kept across restarts)")
    applied_at: float | None
    calibration: dict[str, Any] | None = Field(description="the CAL.toml values in use")
    file: str | None = Field(description="where the dashboard's calibration is saved")


class CalibrationOut(BaseModel):
    available: bool = Field(description="false during a replay (its rig is the recording's)")
    applied: AppliedOut
    session: SessionOut | None
    capture_pairs: int = Field(description="frame pairs one capture collects")


def _control(request: Request) -> CalibrationControl:
    control: CalibrationControl = request.app.state.service.calibrations
    return control


def _state(request: Request) -> dict[str, Any]:
    svc = request.app.state.service
    return {**_control(request).describe(),
            "capture_pairs": capture_pairs(svc.settings.ranging_hz)}


@router.get("/api/calibration", response_model=CalibrationOut, operation_id="getCalibration")
async def get_calibration(request: Request) -> Any:
    """The calibration in use, and the wizard's session (spots, captures, last fit)."""
    return _state(request)


@router.post("/api/calibration/session", response_model=CalibrationOut,
             operation_id="startCalibrationSession", dependencies=[Depends(require_token)],
             responses=error_responses(401, 409, 422))
async def post_session(request: Request, body: SessionIn | None = None) -> Any:
    """Start the wizard over: a plan of spots, nothing captured yet."""
    spots = None if body is None or body.spots is None else [
        Spot(s.label, s.x_mm, s.y_mm) for s in body.spots]
    try:
        _control(request).new_session(spots)
    except ControlError as exc:
        return control_error(exc)
    return _state(request)


@router.post("/api/calibration/capture", status_code=202, response_model=JobOut,
             operation_id="captureCalibrationSpot",
             dependencies=[Depends(require_token)],
             responses=job_accepted_responses(409, 422))
async def post_capture(request: Request, body: CaptureIn | None = None) -> Any:
    """Capture about two seconds of frames with the target on ``spot`` (or the frame empty)
    as a ``calibration-capture`` job."""
    return start_job(request, CAPTURE, {"spot": None if body is None else body.spot})


@router.post("/api/calibration/fit", status_code=202, response_model=JobOut,
             operation_id="fitCalibration",
             dependencies=[Depends(require_token)], responses=job_accepted_responses(409))
async def post_fit(request: Request) -> Any:
    """Fit and score the captured spots as a ``calibration-fit`` job; nothing is applied."""
    return start_job(request, FIT)


@router.post("/api/calibration/apply", response_model=CalibrationOut,
             operation_id="applyCalibration", dependencies=[Depends(require_token)],
             responses=error_responses(401, 409, 422, 503))
async def post_apply(request: Request, body: ApplyIn) -> Any:
    """Use an accepted fit from now on (and after a restart); a refused fit is a 409."""
    try:
        await _control(request).apply(body.fit_id)
    except ControlError as exc:
        return control_error(exc)
    return _state(request)


@router.delete("/api/calibration/applied", response_model=CalibrationOut,
               operation_id="undoCalibration", dependencies=[Depends(require_token)],
               responses=error_responses(401, 409))
async def delete_applied(request: Request) -> Any:
    """Stop using the calibration applied from the dashboard (back to the one the service
    started with, or none)."""
    try:
        await _control(request).undo()
    except ControlError as exc:
        return control_error(exc)
    return _state(request)
