"""The calibration wizard's session: where the target goes, and what was captured there.

One session per service (the wizard is a one-person job at the rig). A new session (a new
plan of spots) forgets every capture and fit. Captures are frame pairs as the acquisition
published them, at most :data:`MAX_PAIRS_PER_SPOT` per spot, so a session stays small.
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from tracking.frames import ZoneFrame
from tracking.geometry import Rig

Pair = Mapping[str, ZoneFrame | None]

MAX_PAIRS_PER_SPOT = 300
MIN_SPOTS = 3
"""Fewer spots cannot be scored by leaving one out (and two barely fix a sensor's yaw)."""
SPOT_FRACTIONS = ((0.35, 0.35), (0.70, 0.35), (0.35, 0.70), (0.70, 0.70), (0.52, 0.52))
"""Default spots as fractions of the baseline: the paper's four positions (330|660 mm on its
940 mm baseline) and one near the middle, spread over the frame."""


@dataclass(frozen=True)
class Spot:
    """A place on the floor where the user puts the target (the cylinder's axis, mm)."""

    label: str
    x_mm: float
    y_mm: float

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "x_mm": self.x_mm, "y_mm": self.y_mm}


def default_spots(rig: Rig) -> list[Spot]:
    """Five spots inside the frame, scaled to the rig's baseline (10 mm steps)."""
    base = rig.baseline_mm
    x0 = rig.sensors[0].x_mm if rig.sensors else 0.0
    y0 = rig.sensors[0].y_mm if rig.sensors else 0.0
    return [Spot(f"P{i + 1}", round((x0 + fx * base) / 10.0) * 10.0,
                 round((y0 + fy * base) / 10.0) * 10.0)
            for i, (fx, fy) in enumerate(SPOT_FRACTIONS)]


@dataclass
class CalibrationSession:
    """The plan, the captures and the last fit (its ``fit_id`` names it for applying)."""

    spots: list[Spot]
    id: str = field(default_factory=lambda: secrets.token_hex(4))
    started: float = field(default_factory=time.time)
    empty: list[Pair] = field(default_factory=list)
    captured: dict[str, list[Pair]] = field(default_factory=dict)
    fit: dict[str, Any] | None = None
    """The last fit's result (what the fit job returned), with its ``fit_id``."""
    fit_calibration: Any = None
    """The last fit's :class:`tracking.calibration.Calibration` (applied on request)."""

    def spot(self, label: str) -> Spot:
        for spot in self.spots:
            if spot.label == label:
                return spot
        raise KeyError(label)

    def store(self, label: str | None, pairs: Sequence[Pair]) -> None:
        """Keep a capture (``label`` None: the empty frame); a new capture of the same spot
        replaces the old one, and any fit made before is forgotten (it is out of date)."""
        kept = list(pairs)[-MAX_PAIRS_PER_SPOT:]
        if label is None:
            self.empty = kept
        else:
            self.spot(label)
            self.captured[label] = kept
        self.fit = None
        self.fit_calibration = None

    def spots_captured(self) -> list[Spot]:
        return [s for s in self.spots if self.captured.get(s.label)]

    def ready_to_fit(self) -> str | None:
        """None when a fit can run, else what is missing (in words)."""
        done = len(self.spots_captured())
        if done < MIN_SPOTS:
            return (f"{done} of the spots captured; capture at least {MIN_SPOTS} (all "
                    f"{len(self.spots)} is better) before fitting")
        return None

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id, "started": self.started,
            "spots": [{**s.to_dict(), "pairs": len(self.captured.get(s.label, []))}
                      for s in self.spots],
            "empty_pairs": len(self.empty),
            "ready": self.ready_to_fit() is None, "missing": self.ready_to_fit(),
            "fit": self.fit,
        }
