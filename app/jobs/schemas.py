"""The job as the API documents it (``JobOut``), plus each kind's result."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field


class JobErrorOut(BaseModel):
    error: str = Field(description="short kind: cancelled, shutdown, no_frames, conflict, "
                       "internal, ...")
    detail: str = Field(description="what happened, in words a user understands")


class BackgroundResultOut(BaseModel):
    """``background``: the model was learnt and saved."""

    model_config = ConfigDict(extra="allow")
    saved: bool
    resolution: int = Field(description="zones per sensor the model is for")
    sensors: list[str]
    file: str = Field(description="file name in the state directory")


class RecordingResultOut(BaseModel):
    """``recording``: what was written (also for a cancelled recording: the file stays)."""

    model_config = ConfigDict(extra="allow")
    file: str = Field(description="name for GET /api/recordings/{name}")
    frames: int
    bytes: int
    dropped: int = Field(description="frames lost because the disk fell behind")
    seconds: float
    stopped_by: str = Field(description="why it ended: stop requested, the duration, the "
                            "storage limit, a change of zone count")


class JobOut(BaseModel):
    """A job: long work the API runs in the background (contracts.md, HTTP)."""

    id: str
    kind: str = Field(description="background, recording, ...")
    state: Literal["queued", "running", "done", "failed", "cancelled"] = Field(
        description="done, failed and cancelled are final")
    progress: float = Field(ge=0, le=1, description="0-1, never decreases; 1 when done")
    message: str | None = Field(None, description="what it is doing now, for a progress line")
    params: dict[str, Any] = Field(default_factory=dict, description="what it was asked")
    created: float = Field(description="Unix time it was accepted")
    started: float | None = Field(None, description="Unix time it started running")
    finished: float | None = Field(None, description="Unix time it ended")
    result: BackgroundResultOut | RecordingResultOut | dict[str, Any] | None = Field(
        None, description="when done (and a cancelled recording's partial file)")
    error: JobErrorOut | None = Field(None, description="when failed or cancelled: why")


class JobListOut(BaseModel):
    jobs: list[JobOut] = Field(description="running and recent jobs, newest first")
    kinds: list[str] = Field(description="the job kinds this service runs")
