"""The one error shape every endpoint answers with, and the table of its kinds.

Every 4xx/5xx body is an :class:`ErrorBody`: ``error`` (a short kind from
:data:`ERROR_KINDS`), ``detail`` (what is wrong and what to do) and, where they apply,
``fields`` (422: field -> problem) and ``job`` (409 of a job request: the job in the way,
whose ``Location`` header is also set). docs/api.md shows the same table.
"""

from __future__ import annotations

from typing import Any

from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

from app.jobs.schemas import JobOut
from app.service.control import ControlError

ERROR_KINDS: dict[int, str] = {
    400: "bad_request", 401: "unauthorized", 403: "forbidden", 404: "not_found",
    405: "method_not_allowed", 409: "conflict", 413: "too_large", 422: "invalid",
    500: "internal", 503: "unavailable",
}
"""HTTP status -> ``error``. 503 is also ``no_data`` (no snapshot yet)."""


class ErrorBody(BaseModel):
    """Every error answer (4xx and 5xx) of the API."""

    error: str = Field(description="short machine-readable kind: " + ", ".join(
        sorted(set(ERROR_KINDS.values()) | {"no_data"})))
    detail: str = Field(description="what went wrong and what to do")
    fields: dict[str, str] | None = Field(None, description="per-field problems (422)")
    job: JobOut | None = Field(None, description="409 to a job request: the job that is "
                               "already running (its URL is in the Location header)")


_DESCRIPTIONS = {
    401: "missing or wrong bearer token",
    404: "no such resource",
    409: "refused in the current state (the detail says why and what to do)",
    413: "request body too large",
    422: "invalid input; the field is named",
    503: "no frames (yet)",
}


def error_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for these error statuses, all :class:`ErrorBody`."""
    return {s: {"model": ErrorBody, "description": _DESCRIPTIONS.get(s, ERROR_KINDS[s])}
            for s in statuses}


def error_kind(status: int) -> str:
    return ERROR_KINDS.get(status, "error")


def error_response(status: int, detail: str, *, fields: dict[str, str] | None = None,
                   error: str | None = None, headers: dict[str, str] | None = None,
                   **extra: Any) -> JSONResponse:
    body: dict[str, Any] = {"error": error or error_kind(status), "detail": detail}
    if fields:
        body["fields"] = fields
    body.update({k: v for k, v in extra.items() if v is not None})
    return JSONResponse(body, status_code=status, headers=headers)


def control_error(exc: ControlError) -> JSONResponse:
    """A refused action as its error answer (a job conflict names the job in the way)."""
    running = getattr(exc, "running", None)
    if running is not None:
        return error_response(exc.status, str(exc), fields=exc.fields or None,
                              job=running.to_dict(),
                              headers={"Location": f"/api/jobs/{running.id}"})
    return error_response(exc.status, str(exc), fields=exc.fields or None)
