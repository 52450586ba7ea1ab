"""Recording from the service: start/stop (a ``recording`` job), list, download, delete."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Path, Request, Response
from fastapi.responses import FileResponse
from pydantic import BaseModel, ConfigDict, Field

from app.jobs.routes import job_accepted_responses, jobs_of, start_job
from app.jobs.schemas import JobOut
from app.recordings.library import RecordingLibrary
from app.recordings.recorder import KIND, MAX_SECONDS
from app.service.control import ControlError
from app.web.auth import require_token
from app.web.errors import control_error, error_responses

router = APIRouter(tags=["recordings"])

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$"
NAME = Path(description="the recording's file name, as GET /api/recordings lists it",
            pattern=NAME_PATTERN)
STOP_WAIT_S = 1.0
"""A stop flushes and closes the file: well under this unless the disk hangs."""


class RecordingIn(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)  # false is not 0 s
    name: str | None = Field(None, max_length=100,
                             description="file name in the state dir's recordings/ "
                             "(.jsonl appended unless it ends in .jsonl or .jsonl.gz; "
                             "default rec-<UTC time>.jsonl)")
    seconds: float | None = Field(None, gt=0, le=MAX_SECONDS,
                                  description="stop by itself after this long (default 3600)")


class RecordingFileOut(BaseModel):
    name: str
    bytes: int
    modified: float = Field(description="Unix time of the last write")
    recording: bool = Field(description="being written now (download once it stops)")
    url: str = Field(description="GET it to download, DELETE it to remove it")


class RecordingListOut(BaseModel):
    recordings: list[RecordingFileOut] = Field(description="newest first")
    used_bytes: int
    max_bytes: int = Field(description="recordings_max_mb: a recording stops at this size")
    active_job: str | None = Field(description="id of the running recording job, if any")


FILE_LINKS = {
    "downloadRecording": {"operationId": "downloadRecording",
                          "parameters": {"name": "$response.body#/recordings/0/name"}},
    "deleteRecording": {"operationId": "deleteRecording",
                        "parameters": {"name": "$response.body#/recordings/0/name"}},
}


def _library(request: Request) -> RecordingLibrary:
    library: RecordingLibrary = request.app.state.service.recordings
    return library


def _recording_now(request: Request) -> str | None:
    job = jobs_of(request).active(KIND)
    return None if job is None else str(job.params.get("name"))


@router.post("/api/recording/start", status_code=202, response_model=JobOut,
             operation_id="startRecording", dependencies=[Depends(require_token)],
             responses=job_accepted_responses(409, 422))
async def post_recording_start(request: Request, body: RecordingIn | None = None) -> Any:
    """Record every frame to ``<state dir>/recordings/<name>`` (contracts.md format) as a
    ``recording`` job, until stopped, ``seconds`` are up or the storage limit is reached."""
    return start_job(request, KIND, body.model_dump() if body else {})


@router.post("/api/recording/stop", response_model=JobOut, operation_id="stopRecording",
             dependencies=[Depends(require_token)],
             responses={200: {"description": "the finished recording job", "links": {
                 "downloadRecording": {"operationId": "downloadRecording",
                                       "parameters": {"name": "$response.body#/result/file"}}}},
                 **error_responses(401, 409)})
async def post_recording_stop(request: Request) -> Any:
    """Stop the running recording; answers with its job, ended, the file in ``result``."""
    jobs = jobs_of(request)
    job = jobs.active(KIND)
    if job is None:
        return control_error(ControlError("not recording: POST /api/recording/start first"))
    try:
        jobs.request_stop(job.id)
    except ControlError as exc:
        return control_error(exc)
    return (await jobs.wait(job.id, STOP_WAIT_S)).to_dict()


@router.get("/api/recordings", response_model=RecordingListOut, operation_id="listRecordings",
            responses={200: {"description": "the recordings", "links": FILE_LINKS}})
async def list_recordings(request: Request) -> Any:
    """Every recording in the state directory, with its size and download URL."""
    library = _library(request)
    now = _recording_now(request)
    files = library.files()
    return {"recordings": [{"name": f.name, "bytes": f.bytes, "modified": f.modified,
                            "recording": f.name == now, "url": f"/api/recordings/{f.name}"}
                           for f in files],
            "used_bytes": sum(f.bytes for f in files), "max_bytes": library.max_bytes,
            "active_job": getattr(jobs_of(request).active(KIND), "id", None)}


@router.get("/api/recordings/{name}", operation_id="downloadRecording",
            response_class=FileResponse,
            responses={200: {"description": "the recording file (JSON Lines, or gzip)",
                             "content": {"application/x-ndjson": {"schema": {
                                 "type": "string", "format": "binary"}},
                                 "application/gzip": {"schema": {
                                     "type": "string", "format": "binary"}}}},
                       **error_responses(404, 409, 422)})
async def download_recording(request: Request, name: str = NAME) -> Any:
    """Download a recording (409 while it is still being written)."""
    try:
        path = _library(request).existing(name)
    except ControlError as exc:
        return control_error(exc)
    if path.name == _recording_now(request):
        return control_error(ControlError(f"{path.name} is still being recorded: stop it "
                                          "first (POST /api/recording/stop)"))
    gz = path.name.endswith(".gz")
    return FileResponse(path, filename=path.name,
                        media_type="application/gzip" if gz else "application/x-ndjson")


@router.delete("/api/recordings/{name}", status_code=204, operation_id="deleteRecording",
               dependencies=[Depends(require_token)], response_class=Response,
               responses={204: {"description": "deleted"},
                          **error_responses(401, 404, 409, 422)})
async def delete_recording(request: Request, name: str = NAME) -> Response:
    """Delete a recording (409 while it is being written: stop it first)."""
    library = _library(request)
    try:
        path = library.existing(name)
        if path.name == _recording_now(request):
            raise ControlError(f"{path.name} is being recorded: stop it first "
                               "(POST /api/recording/stop)")
        library.delete(name)
    except ControlError as exc:
        return control_error(exc)
    return Response(status_code=204)
