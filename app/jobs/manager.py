"""Runs jobs as tasks on the service's event loop, one of a kind at a time.

A request that starts long work gets its job at once (``202 Accepted``) and the work goes
on in a task the manager owns: a client that disconnects does not stop it, and the
acquisition loop is never waited on (job bodies await frames and hand blocking work to
threads). Every change of a job (state, progress, message) goes to the listeners (the
WebSocket's ``job`` messages). Finished jobs are kept for ``max_finished`` more jobs, so
the list stays bounded however long the service runs. ``close`` cancels what still runs,
for a clean shutdown.

Adding a kind is a :class:`JobKind` and a route: see ``app/jobs/background.py``.
"""

from __future__ import annotations

import asyncio
import collections
import functools
import logging
import secrets
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from app.jobs.model import Job, JobError
from app.service.control import ControlError

log = logging.getLogger(__name__)

MAX_FINISHED_JOBS = 50
"""Finished jobs kept for ``GET /api/jobs`` (the oldest are forgotten first)."""
CANCEL_WAIT_S = 1.0
"""How long ``DELETE /api/jobs/{id}`` waits for a job to wind down before answering."""


class JobFailed(Exception):
    """Raised by a job body for a failure the user can act on (``error``, message)."""

    def __init__(self, message: str, *, error: str = "failed") -> None:
        super().__init__(message)
        self.error = error


class JobConflict(ControlError):
    """409: a job of this kind (or one it excludes) is already queued or running."""

    def __init__(self, running: Job) -> None:
        super().__init__(f"a {running.kind} job is already {running.state}: {running.id}; "
                         f"wait for it (GET /api/jobs/{running.id}) or cancel it "
                         f"(DELETE /api/jobs/{running.id})", status=409)
        self.running = running


class JobFinished(ControlError):
    """409: the job already ended, so there is nothing to cancel or stop."""

    def __init__(self, job: Job) -> None:
        super().__init__(f"job {job.id} already ended ({job.state}); nothing to cancel",
                         status=409)
        self.job = job


class JobNotFound(ControlError):
    """404: no job with that id (never existed, or forgotten among older jobs)."""

    def __init__(self, job_id: str) -> None:
        super().__init__(f"no job {job_id!r}: GET /api/jobs lists the recent ones (the last "
                         f"{MAX_FINISHED_JOBS} finished jobs are kept)", status=404)


class JobContext:
    """What a running job body sees: its parameters, progress and a stop request."""

    def __init__(self, job: Job, notify: Callable[[Job], None]) -> None:
        self.job = job
        self._notify = notify
        self.stop_requested = asyncio.Event()
        """Set by a graceful stop (``POST /api/recording/stop``): finish now, normally."""
        self.partial_result: dict[str, Any] | None = None
        """What a cancelled job leaves behind (shown as its ``result``)."""

    @property
    def params(self) -> dict[str, Any]:
        return self.job.params

    def progress(self, fraction: float, message: str | None = None) -> None:
        """Report progress in [0, 1] (never lowered) and, optionally, what is happening."""
        if self.job.set_progress(fraction, message):
            self._notify(self.job)


JobBody = Callable[[JobContext], Awaitable[dict[str, Any] | None]]
Prepare = Callable[[Mapping[str, Any]], dict[str, Any]]


def _accept_params(params: Mapping[str, Any]) -> dict[str, Any]:
    return dict(params)


@dataclass(frozen=True)
class JobKind:
    """A kind of job: its name, its body and the checks made before it is accepted.

    ``prepare`` runs in the request, before the job exists: it validates and completes the
    parameters or raises :class:`ControlError` (422 / 409), so a request that cannot work
    is refused at once instead of becoming a failed job. ``exclusive_with`` names other
    kinds that must not run at the same time, either way round (a background capture and a
    calibration capture both need the scene to themselves).
    """

    name: str
    run: JobBody
    prepare: Prepare = _accept_params
    exclusive_with: frozenset[str] = field(default_factory=frozenset)


class JobManager:
    """The service's jobs: submit, look up, cancel, stop gracefully, close."""

    def __init__(self, max_finished: int = MAX_FINISHED_JOBS) -> None:
        self._kinds: dict[str, JobKind] = {}
        self._active: dict[str, Job] = {}
        self._finished: collections.OrderedDict[str, Job] = collections.OrderedDict()
        self._max_finished = max_finished
        self._tasks: dict[str, asyncio.Task[None]] = {}
        self._contexts: dict[str, JobContext] = {}
        self._cancel_reasons: dict[str, JobError] = {}
        self._closing = False
        self.listeners: list[Callable[[Job], None]] = []

    # -- kinds ----------------------------------------------------------------------------

    def register(self, kind: JobKind) -> None:
        if kind.name in self._kinds:
            raise ValueError(f"job kind {kind.name!r} is registered twice")
        self._kinds[kind.name] = kind

    @property
    def kinds(self) -> list[str]:
        return sorted(self._kinds)

    # -- look-up --------------------------------------------------------------------------

    def get(self, job_id: str) -> Job:
        job = self._active.get(job_id) or self._finished.get(job_id)
        if job is None:
            raise JobNotFound(job_id)
        return job

    def jobs(self) -> list[Job]:
        """Running and recent jobs, newest first."""
        every = list(self._active.values()) + list(self._finished.values())
        return sorted(every, key=lambda j: j.created, reverse=True)

    def active(self, kind: str) -> Job | None:
        """The queued or running job of ``kind``, if any."""
        return next((j for j in self._active.values() if j.kind == kind), None)

    def context(self, job_id: str) -> JobContext | None:
        """The running job's context (its body's view), for kinds that read it."""
        return self._contexts.get(job_id)

    # -- life cycle -----------------------------------------------------------------------

    def submit(self, kind_name: str, params: Mapping[str, Any] | None = None) -> Job:
        """Accept a job and start it; raises :class:`JobConflict` or the kind's refusal.

        Synchronous on purpose: the check for a running job and the insertion of the new
        one happen with no ``await`` between them, so two requests at once cannot both win.
        """
        if self._closing:
            raise ControlError("the service is shutting down; no new jobs", status=503)
        kind = self._kinds[kind_name]
        blockers = {kind.name} | kind.exclusive_with
        running = next((j for j in self._active.values() if j.kind in blockers
                        or kind.name in self._kinds[j.kind].exclusive_with), None)
        if running is not None:
            raise JobConflict(running)
        prepared = kind.prepare(params or {})
        job = Job(id=secrets.token_hex(6), kind=kind.name, params=prepared)
        ctx = JobContext(job, self._notify)
        self._active[job.id] = job
        self._contexts[job.id] = ctx
        task = asyncio.get_running_loop().create_task(self._run(kind, ctx),
                                                      name=f"job-{kind.name}-{job.id}")
        self._tasks[job.id] = task
        task.add_done_callback(functools.partial(self._finalize, job))
        log.info("job %s (%s) accepted", job.id, job.kind)
        self._notify(job)
        return job

    async def _run(self, kind: JobKind, ctx: JobContext) -> None:
        job = ctx.job
        job.start()
        self._notify(job)
        try:
            result = await kind.run(ctx)
        except asyncio.CancelledError:
            reason = self._cancel_reasons.get(job.id) or JobError("cancelled", "cancelled")
            job.cancel(reason, ctx.partial_result)
            log.info("job %s (%s) cancelled: %s", job.id, job.kind, reason.detail)
            return  # the job ends here; the task itself completes normally
        except ControlError as exc:
            job.fail(JobError(_kind_of(exc.status), str(exc)))
        except JobFailed as exc:
            job.fail(JobError(exc.error, str(exc)))
        except Exception as exc:  # a bug in a job must not take the service down
            log.exception("job %s (%s) crashed", job.id, job.kind)
            job.fail(JobError("internal", f"{job.kind} failed unexpectedly: "
                              f"{type(exc).__name__}: {exc}"))
        else:
            job.succeed(result)
        if job.state == "failed" and job.error is not None:
            log.warning("job %s (%s) failed: %s", job.id, job.kind, job.error.detail)
        else:
            log.info("job %s (%s) %s", job.id, job.kind, job.state)

    def _finalize(self, job: Job, _task: asyncio.Task[None] | None = None) -> None:
        """Task done: move the job to the finished list (trimmed) and tell the listeners."""
        if not job.terminal:  # cancelled before its body ever ran
            reason = self._cancel_reasons.get(job.id) or JobError("cancelled", "cancelled")
            job.cancel(reason)
        self._active.pop(job.id, None)
        self._tasks.pop(job.id, None)
        self._contexts.pop(job.id, None)
        self._cancel_reasons.pop(job.id, None)
        self._finished[job.id] = job
        while len(self._finished) > self._max_finished:
            self._finished.popitem(last=False)
        self._notify(job)

    def _notify(self, job: Job) -> None:
        for listener in self.listeners:
            try:
                listener(job)
            except Exception:  # a broken listener must not break the job
                log.exception("job listener %r failed", listener)

    async def cancel(self, job_id: str, reason: str = "cancelled on request") -> Job:
        """Cancel a queued or running job and wait (briefly) for it to wind down."""
        job = self.get(job_id)
        task = self._tasks.get(job_id)
        if job.terminal or task is None:
            raise JobFinished(job)
        self._cancel_reasons[job_id] = JobError("cancelled", reason)
        task.cancel()
        await asyncio.wait({task}, timeout=CANCEL_WAIT_S)
        return job

    def request_stop(self, job_id: str) -> Job:
        """Ask a running job to finish now, normally (it ends ``done``)."""
        job = self.get(job_id)
        ctx = self._contexts.get(job_id)
        if job.terminal or ctx is None:
            raise JobFinished(job)
        ctx.stop_requested.set()
        return job

    async def wait(self, job_id: str, timeout_s: float | None = None) -> Job:
        """The job once it has ended (or as it is after ``timeout_s``)."""
        job = self.get(job_id)
        task = self._tasks.get(job_id)
        if task is not None:
            await asyncio.wait({task}, timeout=timeout_s)
        return job

    async def close(self, timeout_s: float = 5.0) -> None:
        """Shutdown: refuse new jobs, cancel every running one, wait for them to end."""
        self._closing = True
        tasks = list(self._tasks.items())
        for job_id, task in tasks:
            self._cancel_reasons[job_id] = JobError("shutdown", "cancelled: the service is "
                                                    "shutting down")
            task.cancel()
        if tasks:
            _, pending = await asyncio.wait([t for _, t in tasks], timeout=timeout_s)
            for task in pending:
                log.error("job task %s did not end within %g s", task.get_name(), timeout_s)
        await asyncio.sleep(0)  # let the done-callbacks run


def _kind_of(status: int) -> str:
    return {404: "not_found", 409: "conflict", 422: "invalid", 503: "unavailable"}.get(
        status, "failed")
