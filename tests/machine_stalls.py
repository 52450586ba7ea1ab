"""Telling a frame the machine lost from one the code lost, for tests that count chip frames.

A VL53L7CX keeps only its newest frame: a host that does not read for a frame period loses
one, whatever its code does. On a shared machine the operating system sometimes runs other
work for 50-300 ms and this process not at all (seen here at the same instants by a
separate process), or keeps one of its threads waiting that long; a test that demands no
lost frame then fails for the machine's reasons.

:class:`MachineStalls` is a thread of the test process that sleeps 5 ms at a time and
measures two things the code cannot cause:

* hold-ups of the whole process: a wake-up that comes late *while the process used little
  CPU* means nothing in it could run (a late wake-up while the process was busy, a thread
  holding the GIL or the event loop computing, is the code's and is never counted);
* each thread's time runnable but not run: Linux counts it per thread (``run_delay`` in
  ``/proc/self/task/<tid>/schedstat``), and a thread waiting for the GIL or sleeping is not
  runnable, so this is the scheduler's doing alone.

:func:`unexplained_holes` then keeps only the gaps in a sensor's frame count that these do
not account for: those are the code's, and the tests demand there are none.
"""

from __future__ import annotations

import bisect
import itertools
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

TICK_S = 0.005
"""How often the probe wakes: often enough to see a 20 ms stall, cheap for the process."""
MIN_LATE_S = 0.002
"""Lateness that is recorded, at least: on a machine shared with other work a thread is
held up by a few milliseconds at many wake-ups, and a reading thread that wakes several
times per frame adds those up. Below twice the interpreter's switch interval (1 ms in the
service) a late wake-up may just be a wait for the GIL, which is the code's."""
BUSY_SHARE = 0.25
"""A late wake-up during which the process used at least this share of the time in CPU
was the process's own doing (a thread holding the GIL gets that much even on a machine
shared with other work), not the machine's."""
DELAY_EVERY = 4
"""Threads' run delays are read every this many ticks (20 ms: a frame gap spans more)."""


def _run_delay_s(native_id: int) -> float | None:
    """Seconds the thread has spent runnable but waiting for a CPU (None: not on Linux)."""
    try:
        with open(f"/proc/self/task/{native_id}/schedstat") as f:
            return int(f.read().split()[1]) / 1e9
    except (OSError, IndexError, ValueError):
        return None


@dataclass
class MachineStalls:
    """What the machine imposed on this process (see the module doc)."""

    stalls: list[tuple[float, float]] = field(default_factory=list)
    """Whole-process hold-ups as ``(start_s, end_s)`` monotonic pairs."""
    delays: dict[tuple[str, int], list[tuple[float, float]]] = field(default_factory=dict)
    """Per thread (name, native id), ``(monotonic s, run delay so far s)`` samples."""
    _stop: threading.Event = field(default_factory=threading.Event)

    def _watch(self) -> None:
        late_s = max(MIN_LATE_S, 2 * sys.getswitchinterval())
        last_s, last_cpu = time.monotonic(), time.process_time()
        for tick in itertools.count():
            if self._stop.is_set():
                return
            time.sleep(TICK_S)
            now_s, now_cpu = time.monotonic(), time.process_time()
            gap_s = now_s - last_s
            if gap_s > TICK_S + late_s and now_cpu - last_cpu < BUSY_SHARE * gap_s:
                self.stalls.append((last_s + TICK_S, now_s))   # the late part
            last_s, last_cpu = now_s, now_cpu
            if tick % DELAY_EVERY == 0:
                self._sample_delays(now_s)

    def _sample_delays(self, now_s: float) -> None:
        for thread in threading.enumerate():
            if thread is threading.current_thread() or thread.native_id is None:
                continue
            delay = _run_delay_s(thread.native_id)
            if delay is not None:
                key = (thread.name, thread.native_id)
                self.delays.setdefault(key, []).append((now_s, delay))

    def stalled_s(self, start_s: float, end_s: float) -> float:
        """Seconds the whole process was held up inside ``[start_s, end_s]``."""
        return sum(max(0.0, min(b, end_s) - max(a, start_s)) for a, b in self.stalls)

    def thread_delay_s(self, prefix: str, start_s: float, end_s: float) -> float:
        """Seconds a thread named ``prefix...`` waited for a CPU, from the last sample at or
        before ``start_s`` to the first at or after ``end_s`` (the most of any such thread;
        0 when none was sampled)."""
        most = 0.0
        for (name, _tid), samples in self.delays.items():
            if not name.startswith(prefix):
                continue
            times = [t for t, _ in samples]
            first = max(0, bisect.bisect_right(times, start_s) - 1)
            last = min(len(samples) - 1, bisect.bisect_left(times, end_s))
            most = max(most, samples[last][1] - samples[first][1])
        return most


@contextmanager
def machine_stalls() -> Iterator[MachineStalls]:
    """Watch for machine stalls while the block runs."""
    probe = MachineStalls()
    thread = threading.Thread(target=probe._watch, name="machine-stalls", daemon=True)
    thread.start()
    try:
        yield probe
    finally:
        probe._stop.set()
        thread.join(timeout=1)


def unexplained_holes(frames: Sequence[tuple[int, float]], stalls: MachineStalls,
                      period_s: float, thread: str | None = None) -> list[tuple[int, int]]:
    """Gaps in ``(seq, read at)`` pairs that the machine's hold-ups do not explain.

    A gap of ``n`` frames means the reading thread read nothing for about ``n`` periods
    after it read the frame before the gap, and the time stamp of that frame may itself
    come after the hold-up began: so the hold-up is looked for from the stamp of the frame
    before it. The gap is the machine's if in that window the process was held up, or the
    reading thread (named ``thread...``) kept waiting for a CPU, for at least half the ``n``
    periods the gap needs; a gap with the machine running the reader for most of that time
    is the code's.
    """
    out = []
    for i in range(1, len(frames)):
        (a, t_a), (b, t_b) = frames[i - 1], frames[i]
        if b == a + 1:
            continue
        start_s = frames[i - 2][1] if i >= 2 else t_a - period_s
        needed_s = 0.5 * (b - a - 1) * period_s
        held_s = max(stalls.stalled_s(start_s, t_b),
                     stalls.thread_delay_s(thread, start_s, t_b) if thread else 0.0)
        if b < a or held_s < needed_s:
            out.append((a, b))
    return out


def missed(frames: Sequence[tuple[int, float]]) -> int:
    """Frames missing from the count (what ``frames_missed`` must equal)."""
    return sum(b - a - 1 for (a, _), (b, _) in itertools.pairwise(frames) if b > a + 1)
