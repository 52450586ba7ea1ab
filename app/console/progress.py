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
        spec = ".1f" if unit == "s" else ".0f"
        total = task.total or 0.0
        return Text(f"{task.completed / scale:{spec}}/{total / scale:{spec}} {unit}".rstrip())


class Ticker:
    """What a command calls while it works: ``update(done)``."""

    def __init__(self, progress: Progress | None, task: TaskID | None, *,
                 refresh: bool = False) -> None:
        self._progress = progress
        self._task = task
        self._refresh = refresh
        self._done = 0.0
        self._shown_s = 0.0

    @property
    def done(self) -> float:
        return self._done

    def update(self, done: float, *, description: str | None = None) -> None:
        """Set the amount done (a new description is shown at once)."""
        self._done = done
        if self._progress is None or self._task is None:
            return
        now = time.monotonic()
        if description is None and now - self._shown_s < UPDATE_INTERVAL_S:
            return
        self._shown_s = now
        self._progress.update(self._task, completed=done, description=description,
                              refresh=self._refresh)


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

    ``total`` None draws a busy bar with the elapsed time only. The bar is removed when
    the block ends, so the command's own summary line is what stays on the screen.
    ``redraw=False`` draws only on updates, with no drawing thread of its own (``bench``:
    nothing else may run while a figure is measured).
    """
    stream = sys.stderr if stream is None else stream
    if not shows_bars(stream):
        yield Ticker(None, None)
        return
    columns: list[ProgressColumn | str] = [TextColumn("{task.description}"), BarColumn()]
    if total is not None:
        columns += [TaskProgressColumn(), _Amount()]
    columns.append(TimeElapsedColumn())
    if total is not None:
        columns += ["eta", TimeRemainingColumn()]
    bar = Progress(*columns, console=Console(file=stream), transient=True,
                   auto_refresh=redraw)
    with bar:
        task = bar.add_task(description, total=total, unit=unit)
        ticker = Ticker(bar, task, refresh=not redraw)
        yield ticker
        bar.update(task, completed=ticker.done)


def tracked(items: Iterable[T], description: str, total: float | None,
            done: Callable[[T], float], *, unit: str = "") -> Iterator[T]:
    """``items`` unchanged, with a bar while they are consumed (``done(item)``: how far).

    The bar goes when the items end or the loop that consumes them stops (an error, Ctrl-C).
    """
    with progress(description, total, unit=unit) as bar:
        for item in items:
            yield item
            bar.update(done(item))


def reading(recording: Any, verb: str) -> Iterator[Any]:
    """A recording's items with a bar of how much of the file has been read."""
    return tracked(recording, f"{verb} {recording.path.name}", recording.size_bytes,
                   lambda _: recording.bytes_read, unit="kB")
