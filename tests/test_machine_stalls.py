"""The frame-counting tests' judge of lost frames (``tests/machine_stalls.py``) must excuse
the machine and never the code: a stopped process counts, a busy one does not."""

from __future__ import annotations

import os
import random
import subprocess
import threading
import time

import pytest
from machine_stalls import MachineStalls, machine_stalls, missed, unexplained_holes


def test_a_process_the_machine_stops_is_seen_stalled() -> None:
    # SIGSTOP from outside is what the scheduler or a hypervisor taking the CPU away looks
    # like from inside: the probe was held up about that long
    with machine_stalls() as probe:
        time.sleep(0.1)
        stopped_at = time.monotonic()
        subprocess.run(["sh", "-c", f"kill -STOP {os.getpid()}; sleep 0.2; "
                        f"kill -CONT {os.getpid()}"], check=True)
        time.sleep(0.1)
    assert 0.15 <= probe.stalled_s(stopped_at - 0.05, time.monotonic()) <= 0.5


def test_a_busy_process_is_not_seen_stalled_for_the_time_it_ran() -> None:
    # The code hogging the interpreter (holding the GIL) makes the probe late too: that is
    # the code's, never counted. On a quiet machine nothing is counted at all; on a shared
    # one at most the time the machine did not run the process.
    values = [random.random() for _ in range(1_000_000)]
    with machine_stalls() as probe:
        start_s, start_cpu = time.monotonic(), time.process_time()
        while time.monotonic() < start_s + 0.2:
            pass
        sorted(values)   # one C call that keeps the GIL for a few hundred milliseconds
        wall_s, cpu_s = time.monotonic() - start_s, time.process_time() - start_cpu
    not_run_s = max(0.0, wall_s - cpu_s)
    assert probe.stalled_s(start_s, start_s + wall_s) <= 1.5 * not_run_s + 0.02


def test_only_gaps_a_stall_accounts_for_are_excused() -> None:
    period = 0.1
    stalls = MachineStalls(stalls=[(10.05, 10.25)])   # 0.2 s held up, after frame 2's read
    frames = [(1, 9.9), (2, 10.0), (5, 10.3), (6, 10.4), (9, 10.7)]
    # 2 -> 5 (two frames) lies in the stall; 6 -> 9 has nothing to explain it
    assert unexplained_holes(frames, stalls, period) == [(6, 9)]
    assert missed(frames) == 4
    # a stall half as long as the gap needs still explains it; a shorter one does not
    assert unexplained_holes(frames[:3], MachineStalls(stalls=[(10.05, 10.16)]), period) == []
    assert unexplained_holes(frames[:3], MachineStalls(stalls=[(10.05, 10.14)]), period) == [
        (2, 5)]


def test_a_threads_wait_for_a_cpu_is_read_per_thread() -> None:
    # Linux's run delay of a thread that only sleeps barely moves; the window arithmetic
    # takes the samples around it and the most of the threads with that name
    with machine_stalls() as probe:
        sleeper = threading.Thread(target=time.sleep, args=(0.3,), name="sensor-test_0")
        sleeper.start()
        sleeper.join()
    assert probe.delays, "no run delay read (needs /proc/self/task/*/schedstat)"
    assert any(name == "sensor-test_0" for name, _tid in probe.delays)
    assert probe.thread_delay_s("sensor-test", 0.0, time.monotonic()) < 0.1
    made = MachineStalls(delays={("sensor-x_0", 1): [(1.0, 0.5), (1.1, 0.5), (1.2, 0.7)],
                                 ("sensor-x_0", 2): [(1.0, 0.0), (1.2, 0.05)]})
    assert made.thread_delay_s("sensor-x", 1.05, 1.15) == pytest.approx(0.2)
    assert made.thread_delay_s("sensor-y", 1.05, 1.15) == 0.0
    frames = [(1, 1.0), (2, 1.1), (4, 1.2)]   # one frame missing: needs 0.05 s held
    assert unexplained_holes(frames, made, 0.1, "sensor-x") == []
    assert unexplained_holes(frames, made, 0.1) == [(2, 4)]
