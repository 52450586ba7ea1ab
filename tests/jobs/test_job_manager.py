"""The job manager with small job bodies: one of a kind, cancel, stop, fail, shutdown, retention.

The bodies are plain coroutines (the kinds are plug-ins; the manager is what is tested),
driven by events the test sets, so nothing depends on timing.
"""

from __future__ import annotations

import asyncio
from collections.abc import Mapping
from typing import Any

import pytest

from app.jobs.manager import (
    JobConflict,
    JobContext,
    JobFailed,
    JobFinished,
    JobKind,
    JobManager,
    JobNotFound,
)
from app.jobs.model import Job
from app.service.control import ControlError


class Gate:
    """A job body that reports progress at each step the test allows, then finishes."""

    def __init__(self, steps: int = 3) -> None:
        self.steps = steps
        self.step = asyncio.Event()
        self.started = asyncio.Event()
        self.cleaned_up = False

    async def __call__(self, ctx: JobContext) -> dict[str, Any]:
        self.started.set()
        try:
            for n in range(1, self.steps + 1):
                await self.step.wait()
                self.step.clear()
                ctx.partial_result = {"steps": n}
                ctx.progress(n / self.steps, f"step {n} of {self.steps}")
            return {"steps": self.steps}
        finally:
            self.cleaned_up = True


def watch(manager: JobManager) -> list[tuple[str, str, float]]:
    """Every change the listeners (the WebSocket) are told of: (id, state, progress)."""
    seen: list[tuple[str, str, float]] = []
    manager.listeners.append(lambda job: seen.append((job.id, job.state, job.progress)))
    return seen


async def until(predicate: Any, what: str) -> None:
    for _ in range(500):
        if predicate():
            return
        await asyncio.sleep(0.001)
    raise AssertionError(f"never: {what}")


async def finish(gate: Gate) -> None:
    for _ in range(gate.steps):
        gate.step.set()
        await until(lambda: not gate.step.is_set(), "the body took the step")


async def test_submit_answers_at_once_and_every_change_is_told() -> None:
    manager, gate = JobManager(), Gate(steps=3)
    manager.register(JobKind("capture", gate))
    seen = watch(manager)
    job = manager.submit("capture", {"pairs": 15})
    assert job.state == "queued" and job.params == {"pairs": 15}  # before the body ran
    await gate.started.wait()
    await finish(gate)
    done = await manager.wait(job.id, timeout_s=1)
    assert done.state == "done" and done.result == {"steps": 3}
    states = [s for i, s, _ in seen if i == job.id]
    assert states[:2] == ["queued", "running"] and states[-1] == "done"
    progress = [p for i, _, p in seen if i == job.id]
    assert progress == sorted(progress) and progress[-1] == 1.0
    # the three progress reports were each told: 1/3, 2/3, 1
    assert [round(p, 3) for _, s, p in seen if s == "running"][1:] == [0.333, 0.667, 1.0]


async def test_one_job_of_a_kind_and_the_conflict_names_it() -> None:
    manager, gate, other = JobManager(), Gate(), Gate()
    manager.register(JobKind("capture", gate))
    manager.register(JobKind("recording", other))
    manager.register(JobKind("calibration", Gate(), exclusive_with=frozenset({"capture"})))
    first = manager.submit("capture")
    with pytest.raises(JobConflict, match=f"already (queued|running): {first.id}") as caught:
        manager.submit("capture")
    assert caught.value.status == 409 and caught.value.running is first
    with pytest.raises(JobConflict, match=first.id):  # a kind it excludes is refused too
        manager.submit("calibration")
    second = manager.submit("recording")  # another kind runs alongside
    assert second.state == "queued"
    await finish(gate)
    await manager.wait(first.id, timeout_s=1)
    again = manager.submit("capture")  # once the first ended, a new one is welcome
    assert again.id != first.id
    await manager.close()


async def test_cancel_stops_the_body_runs_its_cleanup_and_keeps_the_partial_result() -> None:
    manager, gate = JobManager(), Gate(steps=5)
    manager.register(JobKind("recording", gate))
    job = manager.submit("recording")
    await gate.started.wait()
    gate.step.set()
    await until(lambda: job.progress > 0, "one step")
    cancelled = await manager.cancel(job.id, "cancelled on request")
    assert cancelled.state == "cancelled" and gate.cleaned_up
    assert cancelled.error is not None and cancelled.error.detail == "cancelled on request"
    assert cancelled.result == {"steps": 1} and cancelled.progress == pytest.approx(0.2)
    with pytest.raises(JobFinished, match="already ended"):
        await manager.cancel(job.id)


async def test_a_job_cancelled_before_it_ran_ends_cancelled_without_running() -> None:
    manager, gate = JobManager(), Gate()
    manager.register(JobKind("capture", gate))
    seen = watch(manager)
    job = manager.submit("capture")
    await manager.cancel(job.id)  # no await between submit and cancel: still queued
    assert job.state == "cancelled" and not gate.started.is_set()
    assert [s for _, s, _ in seen] == ["queued", "cancelled"]


async def test_a_graceful_stop_ends_the_job_done() -> None:
    async def record(ctx: JobContext) -> dict[str, Any]:
        await ctx.stop_requested.wait()
        return {"frames": 42}

    manager = JobManager()
    manager.register(JobKind("recording", record))
    job = manager.submit("recording")
    await asyncio.sleep(0)
    manager.request_stop(job.id)
    assert (await manager.wait(job.id, timeout_s=1)).state == "done"
    assert job.result == {"frames": 42}
    with pytest.raises(JobFinished):
        manager.request_stop(job.id)


async def test_failures_are_reported_in_words_and_the_manager_carries_on() -> None:
    async def no_frames(ctx: JobContext) -> dict[str, Any]:
        raise JobFailed("too few frames arrived; is any sensor delivering?", error="no_frames")

    async def buggy(ctx: JobContext) -> dict[str, Any]:
        return {"x": 1 / 0}

    manager = JobManager()
    manager.register(JobKind("capture", no_frames))
    manager.register(JobKind("buggy", buggy))
    failed = await manager.wait(manager.submit("capture").id, timeout_s=1)
    assert failed.state == "failed" and failed.error is not None
    assert failed.error.to_dict() == {"error": "no_frames", "detail": "too few frames "
                                      "arrived; is any sensor delivering?"}
    crashed = await manager.wait(manager.submit("buggy").id, timeout_s=1)
    assert crashed.state == "failed" and crashed.error is not None
    assert crashed.error.error == "internal" and "ZeroDivisionError" in crashed.error.detail
    assert (await manager.wait(manager.submit("capture").id, timeout_s=1)).state == "failed"


async def test_prepare_refuses_before_a_job_exists() -> None:
    def prepare(params: Mapping[str, Any]) -> dict[str, Any]:
        if not str(params.get("name", "")).isalnum():
            raise ControlError("name: letters and digits only", status=422,
                               fields={"name": "letters and digits only"})
        return {"name": params["name"], "seconds": 3600}

    manager = JobManager()
    manager.register(JobKind("recording", Gate(), prepare=prepare))
    with pytest.raises(ControlError, match="letters and digits") as caught:
        manager.submit("recording", {"name": "../etc"})
    assert caught.value.status == 422 and manager.jobs() == []
    job = manager.submit("recording", {"name": "run1"})
    assert job.params == {"name": "run1", "seconds": 3600}  # completed by prepare
    await manager.close()


async def test_finished_jobs_are_kept_up_to_a_bound_newest_first() -> None:
    async def quick(ctx: JobContext) -> dict[str, Any]:
        return {}

    manager = JobManager(max_finished=3)
    manager.register(JobKind("capture", quick))
    ids = []
    for _ in range(5):
        job = manager.submit("capture")
        await manager.wait(job.id, timeout_s=1)
        ids.append(job.id)
    assert [j.id for j in manager.jobs()] == ids[:1:-1]  # the newest three, newest first
    with pytest.raises(JobNotFound, match="no job"):
        manager.get(ids[0])


async def test_close_cancels_running_jobs_and_refuses_new_ones() -> None:
    manager, gate, other = JobManager(), Gate(), Gate()
    manager.register(JobKind("capture", gate))
    manager.register(JobKind("recording", other))
    jobs: list[Job] = [manager.submit("capture"), manager.submit("recording")]
    await gate.started.wait()
    await manager.close(timeout_s=2)
    assert [j.state for j in jobs] == ["cancelled", "cancelled"]
    assert all(j.error is not None and j.error.error == "shutdown" for j in jobs)
    assert gate.cleaned_up and other.cleaned_up is other.started.is_set()
    with pytest.raises(ControlError, match="shutting down") as caught:
        manager.submit("capture")
    assert caught.value.status == 503
