"""Progress bars on stderr for commands that run longer than a couple of seconds.

Built on ``rich`` (already installed with viser): it draws on the terminal only, so a
command whose stderr goes to a file, a pipe or a journal prints no bar at all, and its
stdout (``--json``, tables) is never touched. Updates are throttled, so a hot loop can
report every step without paying for a redraw each time.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any, TextIO, TypeVar

from rich.console import Console
from rich.progress import (
    BarColumn,
    Progress,
    ProgressColumn,
    Task,
    TaskID,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

T = TypeVar("T")

UPDATE_INTERVAL_S = 0.1
"""Updates closer together than this are merged (the bar redraws ten times a second)."""


class _Amount(ProgressColumn):
    """``12.0/300 s``, ``41/86 kB``, ``3/9 benchmarks``: what is done, in the task's unit."""

    def render(self, task: Task) -> Text:
        unit = str(task.fields.get("unit", ""))
        scale = 1000.0 if unit == "kB" else 1.0
        done = task.completed / scale
        spec = ".1f" if unit == "s" else ".0f"
        if task.total is None:
            return Text(f"{done:{spec}} {unit}".rstrip())
        return Text(f"{done:{spec}}/{task.total / scale:{spec}} {unit}".rstrip())


class Ticker:
    """What a command calls while it works: ``update(done)`` or ``advance(n)``."""

    def __init__(self, progress: Progress | None, task: TaskID | None, *,
                 refresh: bool = False) -> None:
        self._progress = progress
        self._task = task
        self._refresh = refresh
        self._done = 0.0
        self._total: float | None = None
        self._shown_s = 0.0

    @property
    def done(self) -> float:
        return self._done

    def update(self, done: float, *, total: float | None = None,
               description: str | None = None) -> None:
        """Set the amount done (and optionally a new total or description)."""
        self._done = done
        if self._progress is None or self._task is None:
            return
        now = time.monotonic()
        changed = description is not None or (total is not None and total != self._total)
        if not changed and now - self._shown_s < UPDATE_INTERVAL_S:
            return
        self._shown_s = now
        self._total = self._total if total is None else total
        self._progress.update(self._task, completed=done, total=total,
                              description=description, refresh=self._refresh)

    def advance(self, amount: float = 1.0) -> None:
        self.update(self._done + amount)


def shows_bars(stream: TextIO | None = None) -> bool:
    """True when ``stream`` (default stderr) is a terminal a bar can be drawn on.

    Not on a dumb terminal (``TERM=dumb``, Emacs shells), and not when ``TOF_TRACKER_NO_PROGRESS``
    is set (a terminal recorded into a log).
    """
    stream = sys.stderr if stream is None else stream
    if os.environ.get("TOF_TRACKER_NO_PROGRESS") or os.environ.get("TERM") in ("dumb",
                                                                              "unknown"):
        return False
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # replaced or closed streams
        return False


@contextmanager
def progress(description: str, total: float | None, *, unit: str = "",
             stream: TextIO | None = None, redraw: bool = True) -> Iterator[Ticker]:
    """A bar for one task while the ``with`` block runs; a silent :class:`Ticker` off a tty.

    ``total`` None draws a bar without an end (elapsed time only). The bar is removed when
    the block ends, so the command's own summary line is what stays on the screen.
    ``redraw=False`` draws only on updates, with no drawing thread of its own (``bench``:
    nothing else may run while a figure is measured).
    """
    stream = sys.stderr if stream is None else stream
    if not shows_bars(stream):
        yield Ticker(None, None)
        return
    columns: list[ProgressColumn | str] = [TextColumn("{task.description}"), BarColumn(),
                                           TaskProgressColumn(), _Amount(), TimeElapsedColumn()]
    if total is not None:
        columns += ["eta", TimeRemainingColumn()]
    bar = Progress(*columns, console=Console(file=stream), transient=True,
                   auto_refresh=redraw)
    with bar:
        task = bar.add_task(description, total=total, unit=unit)
        ticker = Ticker(bar, task, refresh=not redraw)
        yield ticker
        bar.update(task, completed=ticker.done)


def tracked(items: Iterable[T], description: str, total: float | None, *,
            done: Callable[[T], float] | None = None, unit: str = "") -> Iterator[T]:
    """``items`` unchanged, with a bar while they are consumed (``done(item)``: how far).

    Without ``done`` each item counts one. The bar goes when the items end or the loop
    that consumes them stops (an error, Ctrl-C).
    """
    with progress(description, total, unit=unit) as bar:
        for item in items:
            yield item
            bar.update(done(item) if done is not None else bar.done + 1)


def reading(recording: Any, verb: str) -> Iterator[Any]:
    """A recording's items with a bar of how much of the file has been read."""
    return tracked(recording, f"{verb} {recording.path.name}", recording.size_bytes,
                   done=lambda _: recording.bytes_read, unit="kB")
