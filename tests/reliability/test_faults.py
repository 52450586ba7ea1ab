"""Faults injected at the bus, survived by the real acquisition loop.

Each test runs the whole service (driver, sources, acquisition, pipeline, hub, REST) over
two emulated chips on separate buses and arms a fault on the right one. What a user relies
on: the service keeps answering, the faulty sensor goes to ``retrying`` with a growing,
capped delay and comes back by itself with a full re-init, health says what happened, the
left sensor loses no frame, and no position is made from stale or missing data.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from rel_support import (
    TEST_BACKOFF,
    ObservedService,
    faulted_frames_used,
    invented_positions,
    observed_service,
    seq_holes,
)

FIRMWARE_BYTES = 0x15000
"""86016: the image the driver uploads on every full init (ULD step 8)."""


@dataclass(frozen=True)
class Fault:
    """How to arm one fault and what health must then say about it."""

    kind: str
    count: int | None
    """Events the fault lasts; None = until the test clears it (after the outage shows)."""
    cause: str
    """Words the sensor's ``last_error`` must contain: the real cause, for the log reader."""


FAULTS = [
    # 3 in a row: the driver retries an idempotent read twice before it gives up
    Fault("nack_read", 3, "no acknowledge"),
    Fault("timeout", 3, "timeout"),
    Fault("stuck_data_ready", None, "data-ready"),
    Fault("power_loss", None, "no acknowledge"),
]


def _right(obs: ObservedService) -> Any:
    return obs.health()["sensors"]["right"]


def _inject(obs: ObservedService, fault: Fault) -> None:
    """Arm ``fault`` on the right chip; a lasting one is cleared once the outage shows."""
    bus = obs.rig.buses["right"]
    bus.faults.arm(fault.kind, "right", count=fault.count)
    if fault.count is None:
        # the outage must be visible through the REST API before the chip comes back
        obs.wait(lambda: _right(obs)["state"] in ("retrying", "failed")
                 and _right(obs)["errors"] >= 2, f"right reported down after {fault.kind}")
        assert obs.client.get("/api/health").status_code == 200  # left still delivers
        assert obs.health()["status"] == "degraded"
        bus.faults.clear(fault.kind, "right")
    else:
        obs.wait(lambda: _right(obs)["errors"] >= 1, f"right counts the {fault.kind} fault")


def _recovered(obs: ObservedService) -> bool:
    right = _right(obs)
    pos = obs.position()
    return (right["state"] == "ok" and right["reinits"] >= 2 and pos["valid"]
            and not pos["degraded"] and pos["sensors"] == {"left": "ok", "right": "ok"})


@pytest.mark.parametrize("fault", FAULTS, ids=[f.kind for f in FAULTS])
def test_fault_on_one_sensor_is_survived(tmp_path: Path, firmware: Any, fault: Fault) -> None:
    with observed_service(tmp_path, firmware) as obs:
        obs.wait_healthy()
        first_snap = len(obs.snapshots)
        left_before = len(obs.frames_of("left"))
        written_before = obs.rig.buses["right"].bytes_written

        _inject(obs, fault)
        left_during = len(obs.frames_of("left"))
        obs.wait(lambda: _recovered(obs), f"right back after {fault.kind}")

        health = obs.client.get("/api/health")
        assert health.status_code == 200 and health.json()["status"] == "ok"
        right = health.json()["sensors"]["right"]
        left = health.json()["sensors"]["left"]
        # reported: the error is counted, named, and it took a re-init to come back
        assert right["errors"] >= 1
        assert fault.cause in right["last_error"], right["last_error"]
        assert right["reinits"] >= 2  # 1 at start + at least 1 after the fault
        # retried: the first retry waited TEST_BACKOFF.initial_s = 0.01 s in state retrying
        retries = [r for r in obs.retries if r.sensor == "right"]
        assert retries and retries[0].failures == 1
        assert retries[0].state == "retrying" and retries[0].delay_s == pytest.approx(0.01)
        assert any(s.health["right"].state == "retrying"
                   for s in obs.snapshots_since(first_snap))
        # the left sensor never noticed: no fault, no re-init, no lost chip frame
        assert left["errors"] == 0 and left["reinits"] == 1 and left["state"] == "ok"
        # from the last healthy frame before the fault to recovery (start-up is not the
        # subject): seq counts chip frames, so a frame the loop missed leaves a hole (one
        # the machine cost, by not running the test for a frame period, is not the loop's)
        lefts = obs.frames_of("left")[max(0, left_before - 1):]
        assert seq_holes(obs, lefts) == []
        assert len(lefts) > left_during - left_before + 1 > 0  # kept flowing throughout
        # every published position was made from fresh data, degraded when partial
        snaps = obs.snapshots_since(first_snap)
        assert invented_positions(snaps, obs.service.acquisition.max_frame_age_s()) == []
        if fault.kind == "power_loss":
            # the chip came back in reset: recovery re-uploaded the firmware image
            assert obs.rig.buses["right"].bytes_written - written_before >= FIRMWARE_BYTES
            assert obs.rig.buses["right"].chip("right").image is not None


@pytest.mark.parametrize("kind", ["nack_read", "power_loss"])
def test_a_faulted_sensor_frame_never_makes_a_position(tmp_path: Path, firmware: Any,
                                                       kind: str) -> None:
    """While health says a sensor is retrying, the position must not use its last frame
    nor claim to be a full two-sensor fix (health and position must agree)."""
    fault = next(f for f in FAULTS if f.kind == kind)
    with observed_service(tmp_path, firmware) as obs:
        obs.wait_healthy()
        first_snap = len(obs.snapshots)
        _inject(obs, fault)
        obs.wait(lambda: _recovered(obs), f"right back after {kind}")
        assert faulted_frames_used(obs.snapshots_since(first_snap)) == []


def test_a_sensor_that_never_comes_back(tmp_path: Path, firmware: Any) -> None:
    with observed_service(tmp_path, firmware) as obs:
        obs.wait_healthy()
        first_snap = len(obs.snapshots)
        obs.rig.buses["right"].faults.arm("power_loss", "right", count=None)
        obs.wait(lambda: len([r for r in obs.retries if r.sensor == "right"]) >= 7,
                 "seven failed attempts on right")

        # Backoff: initial 0.01 s doubling, capped at max_s 0.04 s:
        # failures 1..7 -> 0.01, 0.02, 0.04, 0.04, 0.04, 0.04, 0.04;
        # fail_after = 4: retrying for failures 1-3, failed from the 4th on (still retried).
        retries = [r for r in obs.retries if r.sensor == "right"][:7]
        assert [r.failures for r in retries] == [1, 2, 3, 4, 5, 6, 7]
        assert [r.delay_s for r in retries] == pytest.approx(
            [0.01, 0.02, 0.04, 0.04, 0.04, 0.04, 0.04])
        assert [r.state for r in retries] == ["retrying"] * 3 + ["failed"] * 4
        assert TEST_BACKOFF.max_s == 0.04  # the cap the figures above are worked from

        health = obs.client.get("/api/health")
        assert health.status_code == 200  # left still delivers
        body = health.json()
        assert body["status"] == "degraded"
        right, left = body["sensors"]["right"], body["sensors"]["left"]
        assert right["state"] == "failed" and right["errors"] >= 7
        assert "no acknowledge" in right["last_error"]
        frozen = right["frames"]
        left_frames = left["frames"]
        obs.wait(lambda: obs.health()["sensors"]["left"]["frames"] >= left_frames + 5,
                 "left keeps delivering while right is gone")
        assert obs.health()["sensors"]["right"]["frames"] == frozen
        pos = obs.position()
        assert pos["sensors"] == {"left": "ok", "right": "failed"}
        assert pos["degraded"] is True
        if pos["valid"]:
            assert "single_sensor" in pos["flags"]

        # now the left one dies too: no sensor delivers -> 503, no position at all
        obs.rig.buses["left"].faults.arm("power_loss", "left", count=None)
        obs.wait(lambda: obs.client.get("/api/health").status_code == 503,
                 "health 503 with both sensors down")
        assert obs.health()["status"] == "down"
        obs.wait(lambda: not obs.position()["valid"], "no valid position with both down")
        pos = obs.position()
        assert pos["x_mm"] is None and pos["y_mm"] is None

        # both come back: a full re-init each, a valid two-sensor position again
        obs.rig.buses["left"].faults.clear("power_loss", "left")
        obs.rig.buses["right"].faults.clear("power_loss", "right")
        obs.wait_healthy()
        sensors = obs.health()["sensors"]
        assert sensors["left"]["reinits"] >= 2 and sensors["right"]["reinits"] >= 2
        snaps = obs.snapshots_since(first_snap)
        assert invented_positions(snaps, obs.service.acquisition.max_frame_age_s()) == []


@pytest.mark.parametrize(("kind", "count"), [("corrupt_header", 3), ("stream_jump", 1),
                                             ("nack_read", 2)])
def test_frame_faults_and_single_nacks_cost_no_reinit(tmp_path: Path, firmware: Any,
                                                      kind: str, count: int) -> None:
    """A corrupt frame is dropped and counted, a NACK the retry absorbs is counted: the
    sensor stays ``ok`` and nothing is re-uploaded (issue 14: an 86 KB upload per glitch)."""
    with observed_service(tmp_path, firmware) as obs:
        obs.wait_healthy()
        written_before = obs.rig.buses["right"].bytes_written
        obs.rig.buses["right"].faults.arm(kind, "right", count=count)
        counter = "bus_retries" if kind == "nack_read" else "frames_corrupt"
        obs.wait(lambda: _right(obs)[counter] >= count, f"right counts the {kind}")
        frames = _right(obs)["frames"]
        obs.wait(lambda: _right(obs)["frames"] > frames + 5, "right keeps delivering")
        right = _right(obs)
        assert right["state"] == "ok" and right["errors"] == 0 and right["reinits"] == 1
        assert obs.rig.buses["right"].bytes_written - written_before < FIRMWARE_BYTES
