"""The paper's published program as it ran: estimator ``paper-program``.

It reproduces the paper's program and ignores a sensor's ``mirrored``: its zone subset is
the program's, by chip index, whatever the header says about the grid.

The paper's code (``noah-haeske/research``, ``experimentProgram.py``; read, not copied)
differs from what its text describes (that is estimator ``paper``). Reproduced here, quirk
by quirk, so that its real measurements (the paper's Tables 1 and 2) can be compared with
what the same program makes of simulated frames:

1. **4x4 only.** The program never sets a resolution: the ``vl53l5cx`` driver starts at
   4x4, and the program reshapes the 16 distances row-major, ``row = i // 4``,
   ``col = i % 4``, into a 4x4 array (``distance_mm[nb_target_per_zone * i]``, one target
   per zone).
2. **Four anti-diagonal zones.** Each sensor's distance is the minimum of
   ``array[3, 0], array[2, 1], array[1, 2], array[0, 3]``: zones 12, 9, 6 and 3 in chip
   order (:data:`ANTI_DIAGONAL`). The other twelve zones are never looked at.
3. **Sensor two borrows a zone of sensor one.** Sensor two's minimum is
   ``min(array[3, 0], array2[2, 1], array2[1, 2], array2[0, 3])``: its first term is
   zone 12 of SENSOR ONE's array, so a near return in that zone of sensor one also
   becomes sensor two's distance.
4. **No status, no target count.** ``distance_mm`` is used as read: a zone whose
   ``target_status`` says "invalid" counts, and so does a zone with no target at all,
   whose distance field reads 0 (what our recordings and the chip's result buffer hold
   there). A zero on sensor two clamps the cosine to 1 (target on the baseline).
5. **A = 0 stops the program.** ``cos_theta = (A**2 + C**2 - B**2) / (2 * A * C)`` divides
   by zero when sensor one's minimum is 0: the real program would have stopped with
   ``ZeroDivisionError``. Here that frame pair gives no position, flagged
   ``division_by_zero`` (and nothing later is affected).
6. **Hard-coded geometry.** ``C = 940`` and sensor one at ``(0, 0)`` whatever the rig says;
   the result is in the program's frame (sensor one at the origin, sensor two on +x),
   which is the contracts' frame for the paper's rig. The rig's own baseline and poses are
   not used (only which sensor is one and which two: ``rig.sensors[0]`` and ``[1]``).
7. **Float error fix.** The cosine is clamped to [-1, 1] (the program's own line); a clamp
   is flagged ``no_triangle`` here, for the explanation only.
8. **Integer truncation.** ``x3 = int(x1 + A cos(theta))``, ``y3 = int(...)``: truncation
   toward zero, so every estimate is a whole millimetre and on average 0.5 mm low.
9. **Only sensor one's data-ready is checked.** The loop runs when sensor one has a new
   frame and then reads sensor two's result buffer without asking, so sensor two's frame
   may be the one already used (stale). Here: a step without a sensor-one frame gives no
   position (the loop would not run); a step without a sensor-two frame reuses the last
   sensor-two frame seen (flag ``stale``), as the unchecked read would; no sensor-two
   frame yet gives no position.

Our adaptation for 8x8 recordings (the program itself would have read the first 16 of 64
distances, two rows of the 8x8 grid, and produced nonsense): each 2x2 block of the 8x8
grid is merged into the 4x4 zone it covers (:func:`rebin_to_4x4`), as the chip's 4x4 zone
merges the same SPADs into one histogram: among the block's sub-zones that detected a
target, the strongest (by ``signal_per_spad``, else the nearest) and those within
``MERGE_MM`` of it form one peak, reported as their signal-weighted mean distance; a block
with no detection reads 0, like an empty 4x4 zone. This is an approximation (a merged
histogram can favour a different peak), documented in ``docs/validation.md``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from tracking.frames import ZoneFrame
from tracking.geometry import Rig
from tracking.result import TrackResult, ZoneExplanation

NAME = "paper-program"
BASELINE_MM = 940
"""The program's ``C``, hard-coded."""
ANTI_DIAGONAL = (12, 9, 6, 3)
"""Chip-order zones of ``array[3, 0], array[2, 1], array[1, 2], array[0, 3]`` at 4x4."""
BORROWED_ZONE = 12
"""Sensor one's zone that the program also puts into sensor two's minimum."""
MERGE_MM = 150.0
"""8x8 rebinning: sub-zones within this of the block's strongest return merge into its peak
(the simulator's pulse-merge distance, ``drivers/sim/scene.py``)."""


def rebin_to_4x4(frame: ZoneFrame) -> NDArray[np.int64]:
    """The 16 distances a 4x4 frame carries; an 8x8 frame's 2x2 blocks merged (module doc)."""
    dist = np.asarray(frame.distance_mm, dtype=np.float64)
    if frame.resolution == 16:
        return np.trunc(dist).astype(np.int64)
    detected = (frame.nb_target_detected > 0).reshape(4, 2, 4, 2).transpose(0, 2, 1, 3)
    blocks = dist.reshape(4, 2, 4, 2).transpose(0, 2, 1, 3).reshape(16, 4)
    found = detected.reshape(16, 4)
    if frame.signal_per_spad is not None:
        signal = np.asarray(frame.signal_per_spad).reshape(4, 2, 4, 2).transpose(
            0, 2, 1, 3).reshape(16, 4)
        strength = np.where(found, signal, -1.0)
        weights = np.where(found, np.maximum(signal, 1e-9), 0.0)
    else:
        strength = np.where(found, -blocks, -np.inf)
        weights = found.astype(np.float64)
    rows = np.arange(16)
    peak = blocks[rows, np.argmax(strength, axis=1)]
    member = found & (np.abs(blocks - peak[:, None]) <= MERGE_MM)
    w = np.where(member, weights, 0.0)
    total = w.sum(axis=1)
    merged = np.where(total > 0, (w * blocks).sum(axis=1) / np.where(total > 0, total, 1.0),
                      0.0)
    return np.rint(merged).astype(np.int64)


def triangulate(a_mm: int, b_mm: int) -> tuple[int, int, bool]:
    """The program's ``find_third_vertex``: (x, y) truncated, and whether no clamp was needed.

    Raises ``ZeroDivisionError`` for ``a_mm == 0``, as the program did.
    """
    c = BASELINE_MM
    cos_theta = (a_mm**2 + c**2 - b_mm**2) / (2 * a_mm * c)
    clamped = min(1.0, max(-1.0, cos_theta))
    theta = math.acos(clamped)
    return int(a_mm * math.cos(theta)), int(a_mm * math.sin(theta)), clamped == cos_theta


def program_minima(one: NDArray[np.int64], two: NDArray[np.int64]
                   ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """A and B from 4x4 distances of sensor one and two, shape (..., 16) each (quirks 2-4)."""
    a = np.min(one[..., list(ANTI_DIAGONAL)], axis=-1)
    b = np.minimum(one[..., BORROWED_ZONE], np.min(two[..., list(ANTI_DIAGONAL[1:])], axis=-1))
    return a, b


def triangulate_many(a_mm: NDArray[np.int64], b_mm: NDArray[np.int64], *, exact: bool = True
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_],
                                NDArray[np.bool_]]:
    """:func:`triangulate` for arrays: x, y (whole mm), no-clamp flags, and validity (A > 0).

    The cosine is computed in whole arrays; the angle's functions go through ``math`` value
    by value, since numpy's vectorised cos and sin can differ from the C library's in the
    last bit, which truncation turns into a millimetre (``exact=False`` takes numpy's, for
    searches over many hypotheses). Where A = 0 the program would have stopped; x and y are
    NaN there.
    """
    a = np.asarray(a_mm, dtype=np.float64)
    b = np.asarray(b_mm, dtype=np.float64)
    valid = a != 0
    c = float(BASELINE_MM)
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_theta = (a * a + c * c - b * b) / (2.0 * a * c)
    clamped = np.clip(cos_theta, -1.0, 1.0)
    ok = valid & (clamped == cos_theta)
    if not exact:
        angles = np.arccos(np.where(valid, clamped, 1.0))
        return (np.where(valid, np.trunc(a * np.cos(angles)), np.nan),
                np.where(valid, np.trunc(a * np.sin(angles)), np.nan), ok, valid)
    x = np.full(a.shape, np.nan)
    y = np.full(a.shape, np.nan)
    for i in np.ndindex(a.shape):
        if not valid[i]:
            continue
        theta = math.acos(float(clamped[i]))
        x[i] = int(a[i] * math.cos(theta))
        y[i] = int(a[i] * math.sin(theta))
    return x, y, ok, valid


class PaperProgram:
    """The program's loop body per frame pair; remembers sensor two's last frame (quirk 9)."""

    def __init__(self, rig: Rig) -> None:
        if len(rig.sensors) < 2:
            raise ValueError("the paper's program needs two sensors")
        self.one = rig.sensors[0].id
        self.two = rig.sensors[1].id
        self.resolution = rig.resolution
        self._last_two: ZoneFrame | None = None

    def reset(self) -> None:
        """Forget sensor two's last frame (a restart of the program)."""
        self._last_two = None

    def estimate(self, frames: dict[str, ZoneFrame | None], t_s: float) -> TrackResult:
        """The program's printed position for this frame pair (module doc for each quirk)."""
        frame_one = frames.get(self.one)
        frame_two = frames.get(self.two)
        flags: list[str] = []
        if frame_two is None and frame_one is not None and self._last_two is not None:
            frame_two = self._last_two
            flags.append("stale")
        elif frame_two is not None:
            self._last_two = frame_two
        zones = {sid: self._explain(sid, frame) for sid, frame in
                 ((self.one, frame_one), (self.two, frame_two))}
        if frame_one is None or frame_two is None:
            return TrackResult.no_target(t_s, NAME, zones, degraded=True)
        a, b = program_minima(rebin_to_4x4(frame_one), rebin_to_4x4(frame_two))
        xs, ys, oks, valid = triangulate_many(a, b)
        if not valid:
            return TrackResult.no_target(t_s, NAME, zones, flags=("division_by_zero",))
        x, y, ok = float(xs), float(ys), bool(oks)
        if not ok:
            flags.append("no_triangle")
        return TrackResult(t_s=t_s, estimator=NAME, valid=True, x_mm=x, y_mm=y, raw_x_mm=x,
                           raw_y_mm=y, quality=1.0 if ok else 0.0, flags=tuple(flags),
                           zones=zones)

    def _explain(self, sensor_id: str, frame: ZoneFrame | None) -> ZoneExplanation:
        """Zones read (``used``) and never read (``unused``); all ``missing`` without a frame.

        At 8x8 each anti-diagonal 4x4 zone stands for four sub-zones, all marked ``used``.
        """
        resolution = self.resolution if frame is None else frame.resolution
        if frame is None:
            return ZoneExplanation(sensor_id, ("missing",) * resolution)
        read = list(ANTI_DIAGONAL) if sensor_id == self.one else list(ANTI_DIAGONAL[1:])
        used = np.zeros(16, dtype=bool)
        used[read] = True
        if resolution == 64:
            used = np.repeat(np.repeat(used.reshape(4, 4), 2, axis=0), 2, axis=1).ravel()
        return ZoneExplanation(sensor_id, tuple("used" if u else "unused" for u in used))
