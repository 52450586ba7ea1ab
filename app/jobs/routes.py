"""``/api/jobs`` and the routes that start jobs of the built-in kinds (background capture).

A route that starts a job calls :func:`start_job` and answers ``202 Accepted`` with the job
and a ``Location: /api/jobs/{id}``; a conflict is a 409 naming the job in the way. The
OpenAPI links (``getJob``, ``cancelJob``) tell a client, and schemathesis' stateful phase,
how to follow a job from the answer that started it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from fastapi import APIRouter, Depends, Path, Request
from fastapi.responses import JSONResponse

from app.jobs.manager import JobManager
from app.jobs.model import Job
from app.jobs.schemas import JobListOut, JobOut
from app.service.control import ControlError
from app.web.auth import require_token
from app.web.errors import control_error, error_responses

router = APIRouter(tags=["jobs"])

JOB_ID = Path(description="the job's id (from the answer that started it, or GET /api/jobs)",
              max_length=64)
JOB_LINKS = {
    "getJob": {"operationId": "getJob", "parameters": {"job_id": "$response.body#/id"},
               "description": "follow the job (also in the Location header)"},
    "cancelJob": {"operationId": "cancelJob", "parameters": {"job_id": "$response.body#/id"},
                  "description": "cancel the job"},
}
"""Links from any answer whose body is a job to the job's own operations."""


def job_accepted_responses(*errors: int) -> dict[int | str, dict[str, Any]]:
    """``responses`` for a route that starts a job: 202 with links, plus its errors."""
    return {202: {"description": "accepted: the job runs in the background; follow it at "
                  "the Location header", "links": JOB_LINKS,
                  "headers": {"Location": {"description": "/api/jobs/{id}",
                                           "schema": {"type": "string"}}}},
            **error_responses(401, *errors)}


def jobs_of(request: Request) -> JobManager:
    manager: JobManager = request.app.state.service.jobs
    return manager


def accepted(job: Job) -> JSONResponse:
    return JSONResponse(job.to_dict(), status_code=202,
                        headers={"Location": f"/api/jobs/{job.id}"})


def start_job(request: Request, kind: str, params: Mapping[str, Any] | None = None
              ) -> JSONResponse:
    """Submit a job of ``kind``: 202 + Location, or the refusal as an error answer."""
    try:
        job = jobs_of(request).submit(kind, params)
    except ControlError as exc:
        return control_error(exc)
    return accepted(job)


@router.get("/api/jobs", response_model=JobListOut, operation_id="listJobs",
            responses={200: {"description": "running and recent jobs", "links": {
                "getNewestJob": {"operationId": "getJob",
                                 "parameters": {"job_id": "$response.body#/jobs/0/id"}}}}})
async def list_jobs(request: Request) -> Any:
    """Running and recent jobs, newest first (the last 50 finished ones are kept)."""
    manager = jobs_of(request)
    return {"jobs": [j.to_dict() for j in manager.jobs()], "kinds": manager.kinds}


@router.get("/api/jobs/{job_id}", response_model=JobOut, operation_id="getJob",
            responses={200: {"description": "the job", "links": {
                "cancelJob": JOB_LINKS["cancelJob"]}}, **error_responses(404)})
async def get_job(request: Request, job_id: str = JOB_ID) -> Any:
    """A job's state, progress and, once it has ended, its result or error."""
    try:
        return jobs_of(request).get(job_id).to_dict()
    except ControlError as exc:
        return control_error(exc)


@router.delete("/api/jobs/{job_id}", response_model=JobOut, operation_id="cancelJob",
               dependencies=[Depends(require_token)],
               responses=error_responses(401, 404, 409))
async def cancel_job(request: Request, job_id: str = JOB_ID) -> Any:
    """Cancel a queued or running job; answers with the job (``cancelled`` once it has
    wound down, which takes at most about a second). 409 when it has already ended."""
    try:
        job = await jobs_of(request).cancel(job_id)
    except ControlError as exc:
        return control_error(exc)
    return job.to_dict()


@router.post("/api/background", status_code=202, response_model=JobOut,
             operation_id="startBackgroundCapture", dependencies=[Depends(require_token)],
             responses=job_accepted_responses(409), tags=["control"])
async def post_background(request: Request) -> Any:
    """Capture the empty scene (about a second of frames) as a ``background`` job and
    persist it; the job's result names the sensors and the zone count."""
    return start_job(request, "background")
