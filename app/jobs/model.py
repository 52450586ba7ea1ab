"""One job: its state machine, its progress and what it ended with.

A job moves ``queued -> running -> done | failed | cancelled`` (or ``queued -> cancelled``
when cancelled before it started). The three end states are final: a client that saw
``done`` never sees the job change again. Progress only grows, from 0 to 1, so a progress
bar never runs backwards; a job that ends ``done`` ends at 1.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal

JobState = Literal["queued", "running", "done", "failed", "cancelled"]
TERMINAL: frozenset[JobState] = frozenset({"done", "failed", "cancelled"})
_NEXT: dict[JobState, frozenset[JobState]] = {
    "queued": frozenset({"running", "cancelled", "failed"}),
    "running": frozenset({"done", "failed", "cancelled"}),
    "done": frozenset(),
    "failed": frozenset(),
    "cancelled": frozenset(),
}


class InvalidTransition(RuntimeError):
    """A state change the state machine does not allow (a bug in the caller)."""


@dataclass(frozen=True)
class JobError:
    """Why a job failed or was cancelled, in the API's error shape (``error``, ``detail``)."""

    error: str
    detail: str

    def to_dict(self) -> dict[str, str]:
        return {"error": self.error, "detail": self.detail}


@dataclass
class Job:
    """A job's record. Mutated only through its methods, on the event loop."""

    id: str
    kind: str
    params: dict[str, Any] = field(default_factory=dict)
    state: JobState = "queued"
    progress: float = 0.0
    message: str | None = None
    created: float = field(default_factory=time.time)
    started: float | None = None
    finished: float | None = None
    result: dict[str, Any] | None = None
    error: JobError | None = None

    @property
    def terminal(self) -> bool:
        return self.state in TERMINAL

    def _move(self, new: JobState) -> None:
        if new not in _NEXT[self.state]:
            raise InvalidTransition(f"job {self.id} ({self.kind}): {self.state} -> {new} is "
                                    "not allowed")
        self.state = new

    def start(self) -> None:
        self._move("running")
        self.started = time.time()

    def set_progress(self, fraction: float, message: str | None = None) -> bool:
        """Raise the progress to ``fraction`` (clamped to [0, 1], never lowered).

        Returns True when anything visible changed. Ignored once the job has ended.
        """
        if self.terminal:
            return False
        value = min(1.0, max(self.progress, float(fraction)))
        changed = value != self.progress or (message is not None and message != self.message)
        self.progress = value
        if message is not None:
            self.message = message
        return changed

    def succeed(self, result: dict[str, Any] | None) -> None:
        self._move("done")
        self.progress = 1.0
        self.result = result or {}
        self.finished = time.time()

    def fail(self, error: JobError) -> None:
        self._move("failed")
        self.error = error
        self.finished = time.time()

    def cancel(self, error: JobError, result: dict[str, Any] | None = None) -> None:
        """End as cancelled; ``result`` keeps what was made before (a partial recording)."""
        self._move("cancelled")
        self.error = error
        self.result = result
        self.finished = time.time()

    def to_dict(self) -> dict[str, Any]:
        """The job as the API and the WebSocket show it (``JobOut``)."""
        return {
            "id": self.id, "kind": self.kind, "state": self.state,
            "progress": round(self.progress, 4), "message": self.message,
            "params": self.params, "created": self.created, "started": self.started,
            "finished": self.finished, "result": self.result,
            "error": None if self.error is None else self.error.to_dict(),
        }
