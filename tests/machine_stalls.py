"""Telling a frame the machine lost from one the code lost, for tests that count chip frames.

A VL53L7CX keeps only its newest frame: a host that does not read for a frame period loses
one, whatever its code does. On a shared machine the operating system sometimes runs other
work for 50-300 ms and this process not at all (seen here at the same instants by a
separate process); a test that demands no lost frame then fails for the machine's reasons.

:class:`MachineStalls` is a thread of the test process that sleeps 5 ms at a time. A wake-up
that comes late *while the whole process used little CPU* means nothing in the process
could run: the machine held it up, for 300 ms at once or a few milliseconds at every
wake-up when it is shared with other work. A late wake-up during which the process was busy
(a thread holding the GIL, the event loop computing) is the code's, and is never counted.
:func:`unexplained_holes` then keeps only the gaps in a sensor's frame count that the
machine's hold-ups do not account for: those are the code's, and the tests demand none.
"""

from __future__ import annotations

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


@dataclass
class MachineStalls:
    """Stalls the machine imposed on this process, as ``(start_s, end_s)`` monotonic pairs."""

    stalls: list[tuple[float, float]] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)

    def _watch(self) -> None:
        late_s = max(MIN_LATE_S, 2 * sys.getswitchinterval())
        last_s, last_cpu = time.monotonic(), time.process_time()
        while not self._stop.is_set():
            time.sleep(TICK_S)
            now_s, now_cpu = time.monotonic(), time.process_time()
            gap_s = now_s - last_s
            if gap_s > TICK_S + late_s and now_cpu - last_cpu < BUSY_SHARE * gap_s:
                self.stalls.append((last_s + TICK_S, now_s))   # the late part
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
    """Gaps in ``(seq, read at)`` pairs that the machine's stalls do not explain.

    A gap of ``n`` frames means the reading thread read nothing for about ``n`` periods
    after it read the frame before the gap, and the time stamp of that frame may itself
    come after the stall began: so the stall is looked for from the stamp of the frame
    before it. The gap is the machine's if in that window the probe was held up (the
    process not busy) for at least half the ``n`` periods the gap needs; a gap with the
    machine running the process for most of that time is the code's.
    """
    out = []
    for i in range(1, len(frames)):
        (a, t_a), (b, t_b) = frames[i - 1], frames[i]
        if b == a + 1:
            continue
        start_s = frames[i - 2][1] if i >= 2 else t_a - period_s
        if b < a or stalls.stalled_s(start_s, t_b) < 0.5 * (b - a - 1) * period_s:
            out.append((a, b))
    return out


def missed(frames: Sequence[tuple[int, float]]) -> int:
    """Frames missing from the count (what ``frames_missed`` must equal)."""
    return sum(b - a - 1 for (a, _), (b, _) in itertools.pairwise(frames) if b > a + 1)
