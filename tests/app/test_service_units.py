"""The pieces with rules of their own: the hub's one-item slots, backoff, names, origins."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from app.service.acquisition import Backoff
from app.service.hub import Hub
from app.service.snapshot import Snapshot
from app.service.state_store import StateStore
from app.web.ws import RateLimit
from tracking.geometry import Rig
from tracking.result import TrackResult


def _snap(seq: int) -> Snapshot:
    return Snapshot(seq=seq, t_s=float(seq), wall_time=0.0, mode="sim", rig=Rig.paper(),
                    frames={}, health={}, result=TrackResult.no_target(0.0, "best"))


async def test_a_slow_subscriber_holds_one_snapshot_and_counts_the_rest() -> None:
    drops: list[int] = []
    hub = Hub(on_drop=lambda: drops.append(1))
    slow, fast = hub.subscribe(), hub.subscribe()
    got = []
    for seq in range(1, 101):
        hub.publish(_snap(seq))
        got.append((await fast.next()).seq)  # the fast one takes each as it comes
    # 100 published; the slow one never took any: 99 replaced in its slot, 1 pending
    assert got == list(range(1, 101))
    assert slow.dropped == 99 and len(drops) == 99
    assert (await slow.next()).seq == 100
    assert slow.poll() is None
    hub.unsubscribe(slow)
    hub.publish(_snap(101))
    assert hub.subscribers == 1 and slow.poll() is None


async def test_a_new_subscriber_starts_with_the_latest_snapshot() -> None:
    hub = Hub()
    hub.publish(_snap(7))
    sub = hub.subscribe()
    assert (await asyncio.wait_for(sub.next(), 1.0)).seq == 7


def test_backoff_doubles_from_half_a_second_to_thirty() -> None:
    policy = Backoff()
    # 0.5 * 2**(n-1): 0.5, 1, 2, 4, 8, 16, then capped at 30
    assert [policy.delay_s(n) for n in range(1, 9)] == [0.5, 1.0, 2.0, 4.0, 8.0, 16.0,
                                                        30.0, 30.0]


@pytest.mark.parametrize("name", ["../x", "a/b", "..", ".hidden", "x" * 101, "a\\b", ""])
def test_recording_names_cannot_leave_the_directory(tmp_path: Path, name: str) -> None:
    with pytest.raises(ValueError, match="recording name"):
        StateStore(tmp_path).recording_path(name)


def test_recording_names_get_the_jsonl_suffix(tmp_path: Path) -> None:
    store = StateStore(tmp_path)
    assert store.recording_path("run1") == tmp_path / "recordings" / "run1.jsonl"
    assert store.recording_path("a.jsonl.gz").name == "a.jsonl.gz"


async def test_websocket_admissions_pass_in_a_burst_then_one_per_interval() -> None:
    now = [100.0]
    waited: list[float] = []

    async def sleep(seconds: float) -> None:
        waited.append(round(seconds, 6))

    pacer = RateLimit(100.0, 10, clock=lambda: now[0], sleep=sleep)
    for _ in range(30):  # 30 clients arrive at the same instant
        await pacer.wait()
    # 10 go straight through; the other 20 wait their turn, 10 ms apart
    assert len(waited) == 20
    assert waited == [round(0.01 * k, 6) for k in range(1, 21)]
    # a second later the queue has drained and a full burst passes again
    now[0] += 1.0
    waited.clear()
    for _ in range(10):
        await pacer.wait()
    assert waited == []


def test_client_messages_pass_in_a_burst_then_at_the_rate_and_refusals_cost_nothing() -> None:
    now = [50.0]
    limit = RateLimit(10.0, 20, clock=lambda: now[0])
    assert all(limit.take() for _ in range(20))  # the burst
    assert not limit.take()                      # the 21st at the same instant
    assert not limit.take()                      # refusing again books nothing
    now[0] += 0.1                                # one interval at 10/s
    assert limit.take() and not limit.take()
    now[0] += 10.0                               # a long quiet spell refills the burst only
    assert sum(limit.take() for _ in range(30)) == 20
