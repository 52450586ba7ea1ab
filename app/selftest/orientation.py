"""Which half of a sensor's zone grid a hand covered, and what that says about the mounting.

The expected directions come from :mod:`tracking.geometry` (the one definition of where
zone k looks, the chip's mirroring included): the sensor's top half is the zones with
positive elevation, its left half (seen from behind, looking out) positive azimuth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracking.geometry import zone_angles_deg

HALVES = ("top", "bottom", "left", "right")
HAND_NEAR_MM = 400.0
"""A zone that reads closer than this with a valid status sees the hand."""
_VALID = (5, 6, 9)

VERDICTS = {
    ("top", "left"): "as documented (docs/tracking.md)",
    ("top", "right"): "mirrored left-right",
    ("bottom", "left"): "mirrored top-bottom",
    ("bottom", "right"): "rotated 180 degrees",
    ("left", "top"): "rotated 90 degrees (top of the image is the sensor's left)",
    ("right", "bottom"): "rotated 90 degrees (top of the image is the sensor's right)",
    ("left", "bottom"): "rotated 90 degrees and mirrored",
    ("right", "top"): "rotated 90 degrees and mirrored",
}


def half_mask(half: str, resolution: int) -> NDArray[np.bool_]:
    """Zones of ``half`` in chip order, for a sensor mounted as documented."""
    az, el = zone_angles_deg(resolution)
    return {"top": el > 0, "bottom": el < 0, "left": az > 0, "right": az < 0}[half]


@dataclass(frozen=True)
class HalfSeen:
    """The half of the grid that best matches the zones the hand covered."""

    half: str | None
    match: float
    """Jaccard overlap of the covered zones with that half (1.0: exactly that half)."""
    covered: int


def covered_half(distance_mm: NDArray[np.float64], status: NDArray[np.uint8],
                 resolution: int) -> HalfSeen:
    """Which half the near zones form; ``half`` None when fewer than a quarter are near."""
    near = (distance_mm < HAND_NEAR_MM) & np.isin(status, _VALID) & (distance_mm > 0)
    if near.sum() < resolution // 4:
        return HalfSeen(None, 0.0, int(near.sum()))
    scores = {h: float((near & m).sum() / (near | m).sum())
              for h in HALVES for m in [half_mask(h, resolution)]}
    best = max(scores, key=lambda h: scores[h])
    return HalfSeen(best, round(scores[best], 2), int(near.sum()))


def verdict(top_seen: str | None, left_seen: str | None) -> tuple[bool, str]:
    """(as documented?, what the mounting is) from the halves seen for "top" and "left"."""
    if top_seen is None or left_seen is None:
        return False, "no hand seen: hold it 10-30 cm in front of the sensor and try again"
    text = VERDICTS.get((top_seen, left_seen))
    if text is None:
        return False, (f"inconsistent: 'top' covered the {top_seen} half and 'left' the "
                       f"{left_seen} half; repeat the test")
    return (top_seen, left_seen) == ("top", "left"), text
