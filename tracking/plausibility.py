"""Plausible output only: what the pipeline may report as a position, and what it may not.

The tracker smooths and gates, but some outputs would still be wrong in ways a user sees at
once: a dot outside the frame, a dot that jumps across it between two frames, a track
coasting on for half a second after the target left. :class:`OutputGuard` holds the rules,
each with its reason flag:

* ``outside_area``: positions outside the tracked area (the estimator's ``area_mm``: the
  sensors' x span plus ``BestConfig.area_margin_mm`` either side, from behind the sensors by
  that margin to ``BestConfig.depth_factor`` baselines deep) are never valid.
* ``jump``: no valid position implies a speed above ``max_speed_mm_s`` (3 m/s: faster than
  a person walks) relative to the previous valid one, within ``speed_window_s``. A target
  carried to a new spot (the paper's experiment) reappears there once the time since the
  last valid position allows the move.
* coasting: the tracker's prediction without a measurement is reported for at most
  ``coast_valid_s``; after that the result says "no target" until a measurement confirms
  the track again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PlausibilityConfig:
    """Limits of :class:`OutputGuard` (module doc)."""

    max_speed_mm_s: float = 3000.0
    speed_window_s: float = 1.0
    """Only a valid position less than this long ago constrains the next one."""
    coast_valid_s: float = 0.3


class OutputGuard:
    """Checks each position before the pipeline reports it (module doc)."""

    def __init__(self, area_mm: tuple[float, float, float, float],
                 config: PlausibilityConfig | None = None) -> None:
        self.area_mm = area_mm
        self.config = config or PlausibilityConfig()
        self._last: tuple[float, float, float] | None = None

    def reset(self) -> None:
        self._last = None

    def reject(self, t_s: float, x_mm: float, y_mm: float) -> str | None:
        """The reason flag why this position must not be reported, or None (then it is
        taken as the last valid position)."""
        x0, y0, x1, y1 = self.area_mm
        if not (x0 <= x_mm <= x1 and y0 <= y_mm <= y1):
            return "outside_area"
        last = self._last
        if last is not None:
            dt = t_s - last[0]
            if 0.0 <= dt < self.config.speed_window_s and math.hypot(
                    x_mm - last[1], y_mm - last[2]) > self.config.max_speed_mm_s * max(dt, 1e-3):
                return "jump"
        self._last = (t_s, x_mm, y_mm)
        return None
