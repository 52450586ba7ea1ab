"""A bounded store of learning frames spread over the places the target has been.

The rig learner's batch refinement (:mod:`tracking.rig_learning`) refits a few dozen stored
frame pairs at every iteration. What makes them informative is where the target stood:
a range excess that differs between the sensors trades against their yaws at any one
spot, and only spots in different directions from the sensors tell the two apart. So the
store keeps frames per cell of a coarse grid over the floor, a few per cell, and when it
is full it drops the oldest frame of the most crowded cell: a target that stands at one
spot for minutes cannot push out what it taught elsewhere.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

from tracking.frames import ZoneFrame

Frames = Mapping[str, ZoneFrame | None]


@dataclass
class FrameReservoir:
    """Frame pairs kept per ``cell_mm`` cell of the target's fitted position."""

    capacity: int = 48
    per_cell: int = 8
    cell_mm: float = 120.0
    _cells: dict[tuple[int, int], list[Frames]] = field(default_factory=dict)
    _added: int = 0

    def __post_init__(self) -> None:
        if self.capacity < 1 or self.per_cell < 1 or not self.cell_mm > 0:
            raise ValueError("capacity and per_cell must be >= 1, cell_mm positive")

    def add(self, frames: Frames, x_mm: float, y_mm: float) -> bool:
        """Keep this frame pair, seen with the target at (x, y); True when its cell was
        empty before (a new place: worth a refinement)."""
        if not (math.isfinite(x_mm) and math.isfinite(y_mm)):
            return False
        key = (math.floor(x_mm / self.cell_mm), math.floor(y_mm / self.cell_mm))
        cell = self._cells.setdefault(key, [])
        new_place = not cell
        cell.append(dict(frames))
        self._added += 1
        if len(cell) > self.per_cell:
            cell.pop(0)
        if len(self) > self.capacity:
            crowded = max(self._cells.values(), key=len)
            crowded.pop(0)
        return new_place

    def __len__(self) -> int:
        return sum(len(c) for c in self._cells.values())

    def __iter__(self) -> Iterator[Frames]:
        for cell in self._cells.values():
            yield from cell

    @property
    def places(self) -> int:
        """Cells holding at least one frame."""
        return sum(1 for c in self._cells.values() if c)

    @property
    def spread_mm(self) -> float:
        """Largest distance between the centres of two occupied cells (0: one place)."""
        keys = [k for k, c in self._cells.items() if c]
        best = 0.0
        for i, (ax, ay) in enumerate(keys):
            for bx, by in keys[i + 1:]:
                best = max(best, math.hypot(ax - bx, ay - by))
        return best * self.cell_mm

    @property
    def added(self) -> int:
        """Frame pairs offered so far (kept or since dropped)."""
        return self._added
