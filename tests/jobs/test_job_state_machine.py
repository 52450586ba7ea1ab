"""The job state machine: legal moves only, end states final, progress never lower."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.jobs.model import TERMINAL, InvalidTransition, Job, JobError

STOPPED = JobError("cancelled", "cancelled on request")


def test_a_job_runs_from_queued_to_done_with_full_progress() -> None:
    job = Job(id="a1", kind="background")
    assert (job.state, job.progress, job.started, job.finished) == ("queued", 0.0, None, None)
    job.start()
    assert job.state == "running" and job.started is not None
    job.set_progress(0.4, "frame pair 6 of 15")
    job.succeed({"saved": True})
    # a job that is done is done completely: progress 1 even if the body never said so
    assert (job.state, job.progress, job.result) == ("done", 1.0, {"saved": True})
    assert job.finished is not None and job.finished >= job.started


@pytest.mark.parametrize("end", ["succeed", "fail", "cancel"])
def test_end_states_are_final(end: str) -> None:
    job = Job(id="a1", kind="background")
    job.start()
    {"succeed": lambda: job.succeed({}), "fail": lambda: job.fail(JobError("x", "y")),
     "cancel": lambda: job.cancel(STOPPED)}[end]()
    assert job.state in TERMINAL
    snapshot = job.to_dict()
    for again in (job.start, lambda: job.succeed({"other": 1}),
                  lambda: job.fail(JobError("late", "late")), lambda: job.cancel(STOPPED)):
        with pytest.raises(InvalidTransition, match=f"{job.state} -> "):
            again()
    assert job.set_progress(0.99, "late progress") is False  # ignored, not an error
    assert job.to_dict() == snapshot


def test_a_queued_job_can_be_cancelled_but_not_finished_unstarted() -> None:
    job = Job(id="a1", kind="recording")
    with pytest.raises(InvalidTransition, match="queued -> done"):
        job.succeed({})
    job.cancel(STOPPED, result={"file": "x.jsonl"})
    assert job.state == "cancelled" and job.error == STOPPED
    assert job.result == {"file": "x.jsonl"}  # a cancelled recording keeps its file


@given(st.lists(st.floats(min_value=-2, max_value=3, allow_nan=False), max_size=30))
def test_progress_only_grows_and_stays_within_0_and_1(reports: list[float]) -> None:
    job = Job(id="a1", kind="background")
    job.start()
    seen = [job.progress]
    for value in reports:
        job.set_progress(value)
        seen.append(job.progress)
    assert all(0.0 <= p <= 1.0 for p in seen)
    assert seen == sorted(seen)
    # the bar shows the highest report so far, clamped: e.g. [0.2, 0.1, 5] -> 0.2, 0.2, 1.0
    expected = min(1.0, max([0.0, *reports]))
    assert job.progress == expected


def test_set_progress_says_whether_anything_visible_changed() -> None:
    job = Job(id="a1", kind="background")
    job.start()
    assert job.set_progress(0.5) is True
    assert job.set_progress(0.3) is False  # lower: kept at 0.5, nothing to tell anyone
    assert job.set_progress(0.5, "saving") is True  # same value, new message
    assert job.set_progress(0.5, "saving") is False
