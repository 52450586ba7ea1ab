"""The one code path for actions that change state, shared by the REST API and the 3D scene.

REST handlers await these methods on the event loop; the 3D scene's GUI callbacks run in
viser's threads and go through :meth:`Controller.run_threadsafe`. Either way the same
validation, persistence and logging happen.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
from collections.abc import Callable, Coroutine, Mapping
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from app.config import Settings, format_validation_error
from app.service.acquisition import Acquisition
from app.service.state_store import StateStore
from tracking.geometry import Rig

if TYPE_CHECKING:
    from app.jobs.manager import JobManager

log = logging.getLogger(__name__)

LIVE_KEYS = frozenset({"resolution", "ranging_hz", "integration_time_ms", "estimator",
                       "target_radius_mm"})
"""Settings ``PUT /api/config`` may change while running; the rest needs a restart."""
RIG_KEYS = frozenset({"resolution", "ranging_hz", "integration_time_ms", "target_radius_mm"})
"""Settings a replay takes from the recording, so they cannot change during one."""


class ControlError(Exception):
    """A refused action: ``status`` for HTTP, ``fields`` names what was wrong."""

    def __init__(self, message: str, *, status: int = 409,
                 fields: Mapping[str, str] | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.fields = dict(fields or {})


class Controller:
    """Pause/resume, estimator, live config; background capture through the jobs."""

    def __init__(self, acquisition: Acquisition, store: StateStore) -> None:
        self.acq = acquisition
        self.store = store
        self.loop: asyncio.AbstractEventLoop | None = None
        self.jobs: JobManager | None = None
        """Set by the service: long actions (background capture, recording) are its jobs."""
        self._lock = asyncio.Lock()
        self.rig_listeners: list[Callable[[Rig], None]] = []

    @property
    def settings(self) -> Settings:
        return self.acq.settings

    def run_threadsafe(self, coro: Coroutine[Any, Any, Any]) -> concurrent.futures.Future[Any]:
        """Schedule an action from another thread (the 3D scene's GUI callbacks)."""
        if self.loop is None:
            coro.close()
            raise RuntimeError("the service is not running")
        return asyncio.run_coroutine_threadsafe(coro, self.loop)

    @property
    def auth_required(self) -> bool:
        """True when writes need the bearer token (the 3D panel then hides its buttons)."""
        return self.settings.auth_token is not None

    async def set_paused(self, paused: bool) -> None:
        await (self.pause() if paused else self.resume())

    async def pause(self) -> None:
        self.acq.pause()
        log.info("acquisition paused")

    async def resume(self) -> None:
        self.acq.resume()
        log.info("acquisition resumed")

    async def set_estimator(self, name: str) -> Settings:
        return await self.update_config({"estimator": name})

    async def update_config(self, patch: Mapping[str, Any]) -> Settings:
        """Validate ``patch`` on top of the running settings with the same model; apply live.

        Raises :class:`ControlError` (status 422, the fields named) and leaves the running
        configuration exactly as it was when anything is wrong.
        """
        unknown = sorted(k for k in patch if k not in Settings.model_fields)
        if unknown:  # even with a null value: a misspelt key is never silently ignored
            raise ControlError(f"{unknown[0]!r}: unknown setting", status=422,
                               fields={k: "unknown setting" for k in unknown})
        patch = {k: v for k, v in patch.items() if v is not None}  # null: keep the value
        if "zones" in patch:
            raise ControlError("zones: change them with PUT /api/zones (validated, saved, "
                               "applied live)", status=422,
                               fields={"zones": "use PUT /api/zones"})
        fixed = sorted(k for k in patch if k not in LIVE_KEYS)
        if fixed:
            raise ControlError(
                f"{fixed[0]}: cannot change while running; edit the config file and restart "
                f"(live: {', '.join(sorted(LIVE_KEYS))})", status=422,
                fields={k: "not changeable at run time" for k in fixed})
        if self.acq.mode == "replay":
            rig = sorted(k for k in patch if k in RIG_KEYS
                         and patch[k] != getattr(self.settings, k))
            if rig:
                raise ControlError(f"{rig[0]}: fixed by the recording during a replay",
                                   status=422, fields={k: "fixed by the recording"
                                                       for k in rig})
        async with self._lock:
            current = self.settings
            merged = current.model_dump()
            merged.update(patch)
            try:
                new = Settings.model_validate(merged)
            except ValidationError as exc:
                problems = format_validation_error(exc, {})
                fields = {".".join(str(p) for p in e["loc"]) or _guess_field(e["msg"], patch):
                          e["msg"].removeprefix("Value error, ") for e in exc.errors()}
                raise ControlError("; ".join(problems), status=422, fields=fields) from None
            background = None
            if new.resolution != current.resolution:
                background = self._load_background(new.resolution)
            old_rig = self.acq.rig
            await self.acq.apply_settings(new, background)
            if self.acq.rig != old_rig:
                for listener in self.rig_listeners:
                    listener(self.acq.rig)
            changed = {k: v for k, v in patch.items() if getattr(current, k) != getattr(new, k)}
            if changed:
                log.info("configuration changed: %s", changed)
            return new

    def _load_background(self, resolution: int) -> Any:
        data = self.store.load_background(resolution)
        if data is None:
            return None
        try:
            from tracking.background import BackgroundModel

            return BackgroundModel.from_dict(data)
        except Exception as exc:
            log.warning("stored background model ignored: %s", exc)
            return None

    async def capture_background(self) -> dict[str, Any]:
        """Run a ``background`` job to its end (the 3D panel's button; REST answers 202)."""
        if self.jobs is None:
            raise RuntimeError("the service is not running")
        job = self.jobs.submit("background")
        job = await self.jobs.wait(job.id)
        if job.state != "done":
            raise ControlError(job.error.detail if job.error else f"background {job.state}")
        return job.result or {}

    @property
    def recording(self) -> dict[str, Any] | None:
        """The running recording for health: its file, frames so far and job id."""
        jobs = self.jobs
        job = None if jobs is None else jobs.active("recording")
        if jobs is None or job is None:
            return None
        ctx = jobs.context(job.id)
        partial = (ctx.partial_result if ctx is not None else None) or {}
        return {"file": job.params.get("name"), "frames": partial.get("frames", 0),
                "job": job.id}


def _guess_field(message: str, patch: Mapping[str, Any]) -> str:
    """Model-level errors start with the field they are about (``ranging_hz = 60: ...``)."""
    head = message.removeprefix("Value error, ").split(" ", 1)[0].split(":", 1)[0]
    if head in Settings.model_fields:
        return head
    return next(iter(patch), "config")
