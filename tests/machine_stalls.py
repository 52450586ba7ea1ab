"""Telling a frame the machine lost from one the code lost, for tests that count chip frames.

A VL53L7CX keeps only its newest frame: a host that does not read for a frame period loses
one, whatever its code does. On a shared machine the operating system sometimes runs other
work for 50-300 ms and this process not at all (seen here at the same instants by a
separate process); a test that demands no lost frame then fails for the machine's reasons.

:class:`MachineStalls` is a thread of the test process that sleeps 5 ms at a time. A wake-up
that comes late *while the whole process used little CPU* means nothing in the process
could run: the machine stalled it. A late wake-up during which the process was busy (a
thread holding the GIL, the event loop computing) is the code's, and is never counted.
:func:`unexplained_holes` then keeps only the gaps in a sensor's frame count that no
machine stall accounts for: those are the code's, and the tests demand there are none.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

TICK_S = 0.005
"""How often the probe wakes: often enough to see a 20 ms stall, cheap for the process."""
LATE_S = 0.015
"""A wake-up this much later than asked is a stall (if the process was not busy)."""
BUSY_SHARE = 0.5
"""A late wake-up during which the process used at least this share of the time in CPU
was the process's own doing, not the machine's."""


@dataclass
class MachineStalls:
    """Stalls the machine imposed on this process, as ``(start_s, end_s)`` monotonic pairs."""

    stalls: list[tuple[float, float]] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)

    def _watch(self) -> None:
        last_s, last_cpu = time.monotonic(), time.process_time()
        while not self._stop.is_set():
            time.sleep(TICK_S)
            now_s, now_cpu = time.monotonic(), time.process_time()
            gap_s = now_s - last_s
            if gap_s > TICK_S + LATE_S and now_cpu - last_cpu < BUSY_SHARE * gap_s:
                self.stalls.append((last_s, now_s))
            last_s, last_cpu = now_s, now_cpu

    def stalled_s(self, start_s: float, end_s: float) -> float:
        """Seconds of machine stall inside ``[start_s, end_s]``."""
        return sum(max(0.0, min(b, end_s) - max(a, start_s)) for a, b in self.stalls)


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
                      period_s: float) -> list[tuple[int, int]]:
    """Gaps in ``(seq, read at)`` pairs that no machine stall of half a period explains.

    A frame is lost when the host reads nothing for a period; the stall that caused it lies
    between the reads on either side of the gap (the earlier read's time stamp may itself
    come after the stall began, hence a period of margin before it).
    """
    return [(a, b) for (a, t_a), (b, t_b) in itertools.pairwise(frames)
            if b != a + 1 and stalls.stalled_s(t_a - period_s, t_b) < 0.5 * period_s]


def missed(frames: Sequence[tuple[int, float]]) -> int:
    """Frames missing from the count (what ``frames_missed`` must equal)."""
    return sum(b - a - 1 for (a, _), (b, _) in itertools.pairwise(frames) if b > a + 1)
