"""The REST API. Reads come from the latest snapshot; writes go through ``app.service.control``."""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

from fastapi import APIRouter, Depends, Request, Response
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from app import __version__
from app.integrations.service_bridge import OFF_HEALTH
from app.service.control import ControlError, Controller
from app.web import serialize
from app.web.auth import require_token, token_ok
from app.web.config_schema import ConfigOut
from app.web.errors import ErrorBody as ErrorBody
from app.web.errors import control_error as control_error
from app.web.errors import error_response, error_responses

router = APIRouter()


class PositionOut(BaseModel):
    """contracts.md's position plus optional extras (degraded .. paused)."""

    t: float = Field(description="Unix time of the snapshot, s")
    seq: int
    valid: bool
    x_mm: float | None
    y_mm: float | None
    sigma_mm: float | None
    estimator: str
    sensors: dict[str, str] = Field(description="sensor id -> state")
    degraded: bool = False
    flags: list[str] = []
    quality: float = 0.0
    vx_mm_s: float | None = None
    vy_mm_s: float | None = None
    mode: str | None = None
    paused: bool = False


class SensorHealthOut(BaseModel):
    state: Literal["starting", "ok", "retrying", "failed", "paused"]
    frames: int
    frames_missed: int
    errors: int
    reinits: int
    last_frame_age_s: float | None
    last_error: str | None
    retry_in_s: float | None
    bytes_per_frame: int | None
    frames_duplicate: int = 0
    frames_corrupt: int = 0
    bus_retries: int = 0
    warning: str | None = Field(None, description="standing problem, e.g. the L5CX image "
                                "uploaded to an L7CX")


class MqttHealthOut(BaseModel):
    """The MQTT publisher's connection; only ``enabled`` and ``state`` while MQTT is off."""

    enabled: bool
    state: Literal["off", "connecting", "connected", "reconnecting", "unreachable",
                   "auth_failed", "tls_failed", "stopped"]
    broker: str | None = Field(None, description="host:port")
    tls: bool | None = None
    node_id: str | None = None
    topic_root: str | None = Field(None, description="<base_topic>/<node_id>")
    connected_since: float | None = Field(None, description="Unix time of the connect")
    last_error: str | None = Field(None, description="what failed and what to check")
    retry_in_s: float | None = Field(None, description="next connection attempt")
    attempts: int = 0
    connects: int = 0
    published: int = Field(0, description="messages the broker acknowledged")
    replaced: int = Field(0, description="messages superseded before they were sent")
    pending: int = Field(0, description="messages waiting (at most one per topic)")
class HistoryHealthOut(BaseModel):
    state: Literal["starting", "ok", "stopped", "closed", "read_only"] = Field(
        description="stopped: a write failed (full disk ...): see detail; tracking goes on")
    detail: str
    path: str
    queued: int
    written_positions: int
    written_events: int
    dropped: int = Field(description="rows lost: queue full or a failed write")
    db_bytes: int | None
    renamed_aside: str | None = Field(description="where an unreadable database was moved")


class HealthOut(BaseModel):
    status: Literal["ok", "degraded", "down"]
    mode: Literal["real", "sim", "replay"]
    version: str
    paused: bool
    sensors: dict[str, SensorHealthOut]
    viser_port: int | None = Field(description="3D scene port in use (null: 3D off)")
    viser_viewers: int | None = Field(None, description="browsers showing the 3D view now "
                                      "(it draws nothing while this is 0; null: 3D off)")
    ws_clients: int
    recording: dict[str, Any] | None = None
    uptime_s: float
    mqtt: MqttHealthOut = Field(description="the MQTT connection (docs/mqtt.md); it never "
                                "changes status or the HTTP code")
    history: HistoryHealthOut | None = Field(None, description="null: history is off")
    rig: dict[str, Any] | None = Field(
        default=None, description="what best's rig learner found (state, per-sensor "
        "orientation, yaw offset, pitch, range excess and effective radius, distance "
        "convention, and messages in words); null while another estimator runs")


class GridOut(BaseModel):
    sensor: str
    resolution: int
    seq: int | None
    age_s: float | None
    distance_mm: list[int] | None
    target_status: list[int] | None
    nb_target_detected: list[int] | None
    range_sigma_mm: list[int] | None = None
    ambient_per_spad: list[float] | None = None
    signal_per_spad: list[float] | None = None
    reasons: list[str] = Field(description="per zone: used or why it was rejected")
    used: list[int] = Field(description="indices of the zones the estimate used")


class FramesOut(BaseModel):
    seq: int
    t: float
    sensors: dict[str, GridOut]
    reason_codes: list[str]


class OkOut(BaseModel):
    ok: bool = True
    paused: bool | None = None


_ERRORS = error_responses(401, 409, 413, 422, 503)


def _service(request: Request) -> Any:
    return request.app.state.service


def _controller(request: Request) -> Controller:
    ctl: Controller = request.app.state.service.controller
    return ctl


def _no_data() -> JSONResponse:
    return error_response(503, "no snapshot yet: the service is starting", error="no_data")


@router.get("/api/position", response_model=PositionOut, responses={503: _ERRORS[503]},
            tags=["read"])
async def get_position(request: Request) -> Any:
    """The current position estimate (x/y null when there is no target)."""
    snap = _service(request).hub.latest
    if snap is None:
        return _no_data()
    return serialize.position(snap)


@router.get("/api/health", response_model=HealthOut, responses={503: {"model": HealthOut}},
            tags=["read"])
async def get_health(request: Request, response: Response) -> Any:
    """200 while at least one sensor delivers frames, 503 otherwise; per-sensor detail."""
    svc = _service(request)
    health = svc.acquisition.health()
    max_age = svc.acquisition.max_frame_age_s() * 4
    delivering = [h for h in health.values() if h.state == "ok"
                  and h.last_frame_age_s is not None and h.last_frame_age_s <= max_age]
    if svc.acquisition.paused:
        status = "degraded"
        response.status_code = 200
    elif not delivering:
        status = "down"
        response.status_code = 503
    else:
        status = "ok" if len(delivering) == len(health) else "degraded"
    return {
        "status": status, "mode": svc.mode, "version": __version__,
        "paused": svc.acquisition.paused,
        "sensors": {sid: serialize.sensor_health(h) for sid, h in health.items()},
        "viser_port": svc.viser_port, "ws_clients": svc.ws_clients,
        "viser_viewers": None if svc.scene3d is None else svc.scene3d.status()["clients"],
        "recording": svc.controller.recording, "uptime_s": round(svc.uptime_s(), 1),
        "mqtt": OFF_HEALTH if svc.mqtt is None else svc.mqtt.health(),
        "history": None if svc.history is None else dataclasses.asdict(
            svc.history.store.status()),
        "rig": serialize.learned_rig(svc.acquisition.pipeline),
    }


@router.get("/api/frames/latest", response_model=FramesOut, responses={503: _ERRORS[503]},
            tags=["read"])
async def get_frames(request: Request) -> Any:
    """Both sensors' latest grids (chip order) and each zone's verdict."""
    snap = _service(request).hub.latest
    if snap is None:
        return _no_data()
    return serialize.frames(snap)


class AuthOut(BaseModel):
    required: bool = Field(description="writes need 'Authorization: Bearer <token>'")
    accepted: bool = Field(description="the Authorization header of this request is good "
                           "for writes (always true when no token is required)")


@router.get("/api/auth", response_model=AuthOut, tags=["read"], operation_id="checkAuth")
async def get_auth(request: Request) -> Any:
    """Whether writes need a token and whether this request's token is right: the
    dashboard's login checks a token here before it remembers it."""
    settings = _service(request).settings
    return {"required": settings.auth_token is not None,
            "accepted": token_ok(settings, request.headers.get("authorization"))}


@router.get("/api/config", tags=["config"], response_model=ConfigOut,
            operation_id="getConfig")
async def get_config(request: Request) -> Any:
    """The running configuration (the token masked)."""
    return JSONResponse(_service(request).settings.public_dict())


class ConfigPatch(BaseModel):
    """The settings ``PUT /api/config`` changes live; omitted keys keep their value.

    Checked again with the full Settings model (e.g. 8x8 allows at most 15 Hz), so a
    combination the chip refuses is a 422 naming the field.
    """

    model_config = ConfigDict(extra="forbid")

    resolution: Literal[16, 64] | None = Field(None, description="16 (4x4) or 64 (8x8)")
    ranging_hz: int | None = Field(None, ge=1, le=60, description="1-60 at 4x4, 1-15 at 8x8")
    integration_time_ms: int | None = Field(None, ge=2, le=1000)
    estimator: Literal["paper", "paper-program", "best"] | None = None
    target_radius_mm: float | None = Field(None, gt=0, le=1000)


@router.put("/api/config", dependencies=[Depends(require_token)], responses=_ERRORS,
            response_model=ConfigOut, operation_id="updateConfig",
            tags=["config"], openapi_extra={"requestBody": {
                "required": True,
                "content": {"application/json": {"schema": ConfigPatch.model_json_schema()}}}})
async def put_config(request: Request) -> Any:
    """Change live settings, validated by the same model as the config file.

    The body is read here rather than by FastAPI so that a key that exists but needs a
    restart (``port``) gets its own message, not a generic "extra input".
    """
    try:
        patch = await request.json()
    except ValueError:
        return control_error(ControlError("body is not JSON: send an object such as "
                                          '{"estimator": "paper"}', status=422,
                                          fields={"body": "not JSON"}))
    if not isinstance(patch, dict):
        return control_error(ControlError("body must be a JSON object of settings",
                                          status=422, fields={"body": "not an object"}))
    try:
        new = await _controller(request).update_config(patch)
    except ControlError as exc:
        return control_error(exc)
    return JSONResponse(new.public_dict())


@router.post("/api/pause", response_model=OkOut, dependencies=[Depends(require_token)],
             responses=_ERRORS, tags=["control"])
async def post_pause(request: Request) -> Any:
    """Stop ranging (the chips idle); the last snapshot stays readable."""
    await _controller(request).pause()
    return {"ok": True, "paused": True}


@router.post("/api/resume", response_model=OkOut, dependencies=[Depends(require_token)],
             responses=_ERRORS, tags=["control"])
async def post_resume(request: Request) -> Any:
    await _controller(request).resume()
    return {"ok": True, "paused": False}


@router.get("/metrics", tags=["read"], response_class=Response,
            responses={200: {"description": "Prometheus text exposition format",
                             "content": {"text/plain": {"schema": {"type": "string"}}}}})
async def get_metrics(request: Request) -> Response:
    """Prometheus text format."""
    metrics = _service(request).metrics
    return Response(metrics.render(), media_type=metrics.content_type)
