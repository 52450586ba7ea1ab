"""A separate process that notices when the machine itself stops running it.

It sleeps 5 ms at a time and prints every wake-up that came more than
``threshold`` late, with the monotonic time it noticed it. A process that does nothing else
only stalls when the machine does (a hypervisor taking the CPU away, another program
hogging it), so the load bench reports these beside the frames lost: a lost frame during a
machine stall is the machine's, one without is the service's.

Run as ``python -m app.benchmarks.stall_probe [threshold_ms]``; it runs until terminated (each
line is
flushed as it is found, so nothing is lost then).
"""

from __future__ import annotations

import sys
import time

TICK_S = 0.005
"""Often enough to see a 10 ms stall, rarely enough not to load the machine itself."""
DEFAULT_THRESHOLD_MS = 10.0


def watch(threshold_s: float) -> None:
    """Print ``<monotonic s> <lateness ms>`` for each late wake-up, forever."""
    last = time.monotonic()
    while True:
        time.sleep(TICK_S)
        now = time.monotonic()
        if now - last > threshold_s:
            print(f"{now:.6f} {(now - last) * 1e3:.2f}", flush=True)
        last = now


def parse(output: str) -> list[tuple[float, float]]:
    """The probe's lines as (monotonic s, stall ms) pairs."""
    pairs = []
    for line in output.splitlines():
        at, _, ms = line.partition(" ")
        pairs.append((float(at), float(ms)))
    return pairs


if __name__ == "__main__":
    watch((float(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT_THRESHOLD_MS) / 1e3)
