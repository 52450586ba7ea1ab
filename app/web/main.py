"""``create_app``: the FastAPI application and the one ``lifespan`` that owns everything.

Nothing starts at import time. The lifespan starts the acquisition tasks and the 3D scene
and, on shutdown, stops them in reverse order (tasks cancelled, chips stopped, threads and
ports released).
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib.resources
import logging
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app import __version__
from app.calibration.control import CalibrationControl
from app.config import Settings
from app.config_problems import place
from app.integrations.service_bridge import build_publisher
from app.jobs.background import background_kind
from app.jobs.calibration import calibration_kinds
from app.jobs.manager import JobManager
from app.jobs.model import Job
from app.recordings.library import RecordingLibrary
from app.recordings.recorder import recording_kind
from app.replay.control import ReplayControl
from app.service.acquisition import Acquisition, Backoff
from app.service.control import Controller
from app.service.hub import Hub
from app.service.metrics import Metrics
from app.service.snapshot import Mode
from app.service.sources import FrameSource
from app.service.state_store import StateStore
from app.web import serialize
from app.web.errors import error_response
from app.web.openapi import install_openapi
from app.web.ws import ADMISSION_BURST, ADMISSION_RATE_HZ, RateLimit
from app.zones.config import ZoneConfig
from app.zones.runtime import ZoneUpdate
from app.zones.service import ZoneService
from tracking.geometry import Rig

log = logging.getLogger(__name__)

MAX_BODY_BYTES = 64 * 1024
"""Request bodies are small JSON documents; larger ones get 413."""
API_DESCRIPTION = (
    "Position of a target seen by two VL53L7CX time-of-flight sensors. Writes need "
    "`Authorization: Bearer <token>` when `auth_token` is set. Coordinates in mm, per "
    "contracts.md. Long work (background capture, recording) runs as jobs: `202 Accepted` "
    "with `Location: /api/jobs/{id}`. Every error body is an `ErrorBody`.")


def static_dir() -> Path:
    """The dashboard files: the installed ``app.static`` package, else the repo's static/."""
    try:
        files = importlib.resources.files("app.static")
        path = Path(str(files))
        if (path / "index.html").is_file():
            return path
    except (ModuleNotFoundError, TypeError):
        pass
    return Path(__file__).resolve().parent.parent / "static"


class Service:
    """What the routers reach through ``request.app.state.service``."""

    def __init__(self, settings: Settings, mode: Mode, rig: Rig,
                 make_sources: Callable[[], dict[str, FrameSource]], *,
                 calibration: Any = None, backoff: Backoff | None = None,
                 enable_3d: bool | None = None, pipeline_factory: Any = None) -> None:
        self.mode = mode
        self.metrics = Metrics()
        self.hub = Hub(on_drop=self.metrics.ws_dropped.inc)
        self.messages = serialize.MessageCache()
        self.store = StateStore(settings.state_dir())
        self.calibrations = CalibrationControl(
            settings.state_dir(), rig=lambda: self.acquisition.rig,
            rebuild=lambda: self.acquisition.rebuild_pipeline(), started_with=calibration,
            mode=mode)
        self.enable_3d = settings.enable_3d if enable_3d is None else enable_3d
        factory = pipeline_factory or self._default_pipeline_factory
        background = _load_background(self.store, rig.resolution)
        self.acquisition = Acquisition(settings, rig, make_sources(), mode=mode, hub=self.hub,
                                       metrics=self.metrics, pipeline_factory=factory,
                                       background=background, backoff=backoff)
        self.controller = Controller(self.acquisition, self.store)
        self.zones = ZoneService(settings.zones, rig, self.store)
        self.zones.runtime.listeners.append(self._broadcast_zone_changes)
        self.zones.on_replaced.append(self._broadcast_zone_list)
        self.acquisition.zone_step = self.zones.runtime.evaluate
        self.history = _make_history(settings, self.metrics, writable=mode != "replay")
        if self.history is not None and self.history.writable:
            self.zones.runtime.listeners.append(self.history.recorder)
            self.zones.on_replaced.append(self.history.recorder.zones_changed)
        self.jobs = JobManager()
        self.recordings = RecordingLibrary(self.store,
                                           int(settings.recordings_max_mb * 1_000_000))
        self.jobs.register(background_kind(self.acquisition, self.store))
        self.jobs.register(recording_kind(self.acquisition, self.recordings))
        for kind in calibration_kinds(self.acquisition, self.calibrations):
            self.jobs.register(kind)
        self.jobs.listeners.append(self._publish_job)
        self.controller.jobs = self.jobs
        self.controller.rig_listeners.append(self._broadcast_rig)
        self.calibrations.listeners.append(self._broadcast_rig)
        self.replay = ReplayControl(self.acquisition, self.controller)
        self.mqtt = build_publisher(settings, list(self.acquisition.runners), self.controller,
                                    zones=self.zones, metrics=self.metrics.registry)
        self.scene3d: Any = None
        self.ws_clients = 0
        self.ws_admission = RateLimit(ADMISSION_RATE_HZ, ADMISSION_BURST)
        self.started_s = time.monotonic()

    def _default_pipeline_factory(self, rig: Rig, estimator: str, background: Any) -> Any:
        from tracking.pipeline import Pipeline

        return Pipeline(rig, estimator=estimator, calibration=self.calibration,
                        background=background)

    @property
    def settings(self) -> Settings:
        return self.acquisition.settings

    @property
    def calibration(self) -> Any:
        """The calibration in use (from the start, or applied from the dashboard)."""
        return self.calibrations.current

    def _broadcast_rig(self, _changed: Rig | None = None) -> None:
        """A ``rig`` message when the rig changes (a calibration, the zone count, the
        target radius): pages redraw the sensors without reconnecting. It is the rig the
        tracking uses (the calibration applied), as in the ``hello``."""
        self.hub.publish_event("rig", serialize.dumps(
            {"type": "rig", "rig": serialize.rig_info(self.acquisition.pipeline_rig)}
        ).decode())

    @property
    def viser_port(self) -> int | None:
        return None if self.scene3d is None else getattr(self.scene3d, "port", None)

    def uptime_s(self) -> float:
        return time.monotonic() - self.started_s

    def _publish_job(self, job: Job) -> None:
        """Every change of a job goes to the WebSocket clients as a ``job`` message."""
        self.hub.publish_event(f"job:{job.id}", job_message(job))

    def active_job_messages(self) -> list[str]:
        """``job`` messages for the jobs still running (sent to a client as it connects)."""
        return [job_message(j) for j in self.jobs.jobs() if not j.terminal]

    def hello(self) -> dict[str, Any]:
        acq = self.acquisition
        return serialize.hello_message(
            acq.pipeline_rig, self.mode, self.viser_port,
            {sid: r.source.bytes_per_frame for sid, r in acq.runners.items()},
            self.settings.ranging_hz, self.settings.estimator)

    def _broadcast_zone_changes(self, update: ZoneUpdate) -> None:
        """A ``zone`` message per changed zone (keyed by zone: a client that falls behind
        gets each zone's newest state)."""
        for zone_id, text in serialize.zone_messages(update, self.zones.runtime.config):
            self.hub.publish_event(f"zone:{zone_id}", text)

    def _broadcast_zone_list(self, zones: list[ZoneConfig]) -> None:
        self.hub.publish_event("zones", serialize.dumps({"type": "zones", "zones": [
            z.model_dump(mode="json") for z in zones]}).decode())

    async def start(self) -> None:
        self.controller.loop = asyncio.get_running_loop()
        if self.history is not None and self.history.writable:
            self.history.start()
            self.history.recorder.zones_changed(self.zones.runtime.configs)
        if self.mode == "sim":
            log.warning("SIMULATED rig: positions come from the simulator (emulated chips), "
                        "not from real sensors")
        self.acquisition.start()
        if self.mqtt is not None:
            self.hub.add_listener(self.mqtt.on_snapshot)
            self.mqtt.start()
        if self.enable_3d:
            await self._start_scene3d()

    async def _start_scene3d(self) -> None:
        try:
            from app.scene3d.server import Scene3D
        except ImportError as exc:
            log.warning("3D scene unavailable (%s); serving without it", exc)
            return
        try:
            scene = Scene3D(self.settings, self.acquisition.rig, self.controller)
            await asyncio.to_thread(scene.start)
        except Exception as exc:  # a busy port must not take the dashboard down
            log.error("3D scene failed to start on port %s: %s", self.settings.viser_port, exc)
            return
        self.scene3d = scene
        self.hub.add_listener(scene.publish)
        self.controller.rig_listeners.append(scene.set_rig)
        log.info("3D scene on port %s", scene.port)

    async def stop(self) -> None:
        if self.mqtt is not None:  # first, so 'offline' goes out while all else still runs
            await self.mqtt.stop()
        await self.jobs.close()  # recordings closed, captures cancelled: nothing half-done
        await self.acquisition.stop()
        self.zones.runtime.stop(time.time())  # occupied zones clear, and history hears it
        if self.history is not None:
            await self.history.stop()
        if self.scene3d is not None:
            with contextlib.suppress(Exception):
                await asyncio.to_thread(self.scene3d.stop)
            self.scene3d = None


def _make_history(settings: Settings, metrics: Metrics, *, writable: bool) -> Any:
    """The history database's service part, or None when ``[history] enabled = false``.

    A replay reads the history but does not write it: the recording's positions are not
    what happened at the time they are replayed.
    """
    if not settings.history.enabled:
        return None
    from app.history.service import HistoryService

    history = HistoryService(settings.history, settings.state_dir(), writable=writable)
    history.store.on_drop = metrics.history_dropped.inc
    return history
def job_message(job: Job) -> str:
    """The WebSocket ``job`` message: the job object (``JobOut``) with ``type: job``."""
    return serialize.dumps({"type": "job", **job.to_dict()}).decode()


def _load_background(store: StateStore, resolution: int) -> Any:
    data = store.load_background(resolution)
    if data is None:
        return None
    try:
        from tracking.background import BackgroundModel

        model = BackgroundModel.from_dict(data)
    except Exception as exc:
        log.warning("stored background model ignored: %s", exc)
        return None
    log.info("loaded background model from %s", store.background_path(resolution))
    return model


class BodyLimit:
    """ASGI middleware: refuse request bodies over ``limit`` bytes with 413 JSON."""

    def __init__(self, app: ASGIApp, limit: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            await self._too_large(scope, receive, send)
            return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise _TooLarge
            return message

        try:
            await self.app(scope, limited, send)
        except _TooLarge:
            await self._too_large(scope, receive, send)

    async def _too_large(self, scope: Scope, receive: Receive, send: Send) -> None:
        response = JSONResponse({"error": "too_large",
                                 "detail": f"request body over {self.limit} bytes"},
                                status_code=413)
        await response(scope, receive, send)


class _TooLarge(Exception):
    pass


def _allowed_methods(request: Request) -> list[str]:
    """Every method any route serves on this path (Starlette names only the first route's)."""
    methods: set[str] = set()
    for route in request.app.routes:
        match, _ = route.matches(request.scope)
        if match != Match.NONE:
            methods |= set(getattr(route, "methods", None) or ())
    return sorted(methods)


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"no such endpoint: {request.method} {request.url.path}"
        if exc.status_code == 400 and detail == "There was an error parsing the body":
            return JSONResponse({"error": "invalid", "detail": "request body is not valid "
                                 "JSON", "fields": {"body": "not valid JSON"}},
                                status_code=422)
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            allowed = _allowed_methods(request)
            headers["Allow"] = ", ".join(allowed)
            detail = (f"{request.method} is not allowed on {request.url.path}; use "
                      f"{' or '.join(allowed)}")
        return error_response(exc.status_code, detail, headers=headers or None)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        fields = {".".join(str(p) for p in e["loc"] if p != "body") or "body":
                  _problem_text(e, exc.body) for e in exc.errors()}
        detail = "; ".join(f"{k}: {v}" for k, v in fields.items())
        return error_response(422, detail, fields=fields)

    @app.exception_handler(Exception)
    async def crashed(request: Request, exc: Exception) -> JSONResponse:
        """A bug answers in the same error shape (and is logged), never as bare text."""
        log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
        return error_response(500, f"internal error ({type(exc).__name__}); the server log "
                              "has the details")


def _problem_text(err: Any, body: Any) -> str:
    """pydantic's message; inside a list of a JSON body, led by the item's name, e.g.
    ``zones[sofa].kind: ...`` (items by their ``id``, as the config file's messages do)."""
    msg = str(err["msg"]).removeprefix("Value error, ")
    loc = [p for p in err["loc"] if p != "body"]
    if err["loc"][:1] != ("body",) or not any(isinstance(p, int) for p in loc):
        return msg
    return f"{place(loc, body)}: {msg}"


def create_app(settings: Settings, mode: Mode = "sim", *,
               sources: Callable[[], dict[str, FrameSource]] | None = None,
               rig: Rig | None = None, calibration: Any = None,
               backoff: Backoff | None = None, enable_3d: bool | None = None,
               firmware: Any = None, pipeline_factory: Any = None) -> FastAPI:
    """The whole service as an ASGI app.

    ``sources`` builds the frame sources at start (default: the simulated rig through the
    driver and emulator for ``sim``, the I2C chips for ``real``; ``replay`` must pass its
    own). ``rig`` defaults to the settings' rig (a replay passes the recording's).
    """
    rig = rig or settings.rig()
    if sources is None:
        sources = _default_sources(settings, mode, firmware)
    service = Service(settings, mode, rig, sources, calibration=calibration, backoff=backoff,
                      enable_3d=enable_3d, pipeline_factory=pipeline_factory)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        await service.start()
        try:
            yield
        finally:
            await service.stop()

    # FastAPIOffline: /docs (Swagger UI) from files the fastapi-offline package ships, so
    # the API docs work on a LAN without internet. No /redoc: ReDoc's page still loads its
    # logo from a CDN. No validator badge either (it would ask validator.swagger.io).
    app = FastAPIOffline(title="tof-tracker", version=__version__, lifespan=lifespan,
                         description=API_DESCRIPTION, redoc_url=None,
                         swagger_ui_parameters={"validatorUrl": None})
    app.state.service = service
    _install_error_handlers(app)
    install_openapi(app)
    from app.calibration.routes import router as calibration_router
    from app.jobs.routes import router as jobs_router
    from app.recordings.routes import router as recordings_router
    from app.replay.routes import router as replay_router
    from app.web.api import router as api_router
    from app.web.history_api import router as history_router
    from app.web.ws import router as ws_router
    from app.web.zones_api import router as zones_router

    app.include_router(api_router)
    app.include_router(zones_router)
    app.include_router(history_router)
    app.include_router(jobs_router)
    app.include_router(recordings_router)
    app.include_router(replay_router)
    app.include_router(calibration_router)
    app.include_router(ws_router)
    root = static_dir()

    @app.get("/", include_in_schema=False)
    async def index() -> Response:
        return FileResponse(root / "index.html", media_type="text/html")

    if root.is_dir():
        app.mount("/static", StaticFiles(directory=root), name="static")
    app.add_middleware(BodyLimit)
    return app


def _default_sources(settings: Settings, mode: Mode,
                     firmware: Any) -> Callable[[], dict[str, FrameSource]]:
    def build() -> dict[str, FrameSource]:
        from app.service import sources as src

        bundle = firmware
        if bundle is None:
            from drivers.firmware import load_firmware

            bundle = load_firmware(settings.firmware_path, settings.state_dir())
        if mode == "sim":
            return src.sim_sources(settings, bundle)
        if mode == "real":
            return src.chip_sources(settings, bundle)
        raise ValueError("replay mode needs its sources passed to create_app")

    return build
