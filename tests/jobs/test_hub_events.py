"""Event messages (job changes) through the hub: newest per key, bounded, only if asked."""

from __future__ import annotations

import asyncio

from app.service.hub import MAX_PENDING_EVENTS, Hub


async def test_a_newer_event_replaces_an_unsent_one_for_the_same_job() -> None:
    hub = Hub()
    sub = hub.subscribe(events=True)
    hub.publish_event("job:a", '{"id": "a", "progress": 0.2}')
    hub.publish_event("job:b", '{"id": "b", "progress": 0.0}')
    hub.publish_event("job:a", '{"id": "a", "progress": 0.4}')
    # b stays where it was queued; a's older unsent state is gone, its newest comes last
    assert list(sub.take_events()) == ['{"id": "b", "progress": 0.0}',
                                       '{"id": "a", "progress": 0.4}']
    assert list(sub.take_events()) == []


async def test_a_client_that_never_reads_holds_a_bounded_number_of_events() -> None:
    hub = Hub()
    sub = hub.subscribe(events=True)
    for n in range(MAX_PENDING_EVENTS + 40):
        hub.publish_event(f"job:{n}", str(n))
    pending = list(sub.take_events())
    assert len(pending) == MAX_PENDING_EVENTS
    assert pending[0] == "40" and pending[-1] == str(MAX_PENDING_EVENTS + 39)  # oldest dropped


async def test_only_subscribers_that_ask_get_events_and_wait_wakes_for_them() -> None:
    hub = Hub()
    plain, wants = hub.subscribe(), hub.subscribe(events=True)
    waiter = asyncio.create_task(wants.wait())
    await asyncio.sleep(0)
    assert not waiter.done()  # nothing pending yet
    hub.publish_event("job:a", "a")
    await asyncio.wait_for(waiter, timeout=1)
    assert list(wants.take_events()) == ["a"] and list(plain.take_events()) == []
    assert wants.poll() is None  # an event is not a snapshot
