"""How a sensor's zone grid really sits: reversed rows or columns, and a field-of-view scale.

:mod:`tracking.geometry` defines which direction zone ``k`` of an *upright* sensor looks at.
A sensor mounted upside down (roll 180 deg) reports the same grid with its rows and its
columns reversed; a chip whose image is mirrored (a different lens, a breakout that flips
it, a driver that prints rows the other way) reverses the columns only; both together
reverse the rows only. None of these is a small angle a fit can find: they are discrete
alternatives, and :mod:`tracking.rig_learning` and ``tof-tracker calibrate`` test them
against the data. ``fov_scale`` stretches the zones' angles (a chip whose field of view is
a few degrees off ST's 60 deg).

The configuration (and a recording's header) says ``mirrored = true`` for a chip whose
columns run the other way; the grid is mirrored first, then turned by ``roll_deg``. A
roll of 180 deg reverses rows and columns, so the four layouts are, in those settings:
``upright`` (roll r, not mirrored), ``upside_down`` (r + 180, not mirrored), ``mirrored``
(r, mirrored), ``flipped`` (rows reversed: r + 180, mirrored). :func:`header_layout` turns
the setting into the layout the pipeline starts from, :func:`header_setting` a layout back
into the setting, and :func:`advice` says what to change.

A :class:`ZoneLayout` maps chip zone ``k`` to the upright zone whose direction it has:
``permutation(resolution)[k]``. The estimator reads its per-zone constants through it, so
applying a layout costs nothing per frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from tracking.geometry import grid_size, zone_angles_deg, zone_pitch_deg

FloatArray = NDArray[np.float64]

ORIENTATIONS = ("upright", "upside_down", "mirrored", "flipped")
"""The four discrete mountings: rows/columns reversed (no, no), (yes, yes), (no, yes),
(yes, no)."""

_FLAGS = {"upright": (False, False), "upside_down": (True, True),
          "mirrored": (False, True), "flipped": (True, False)}

MEANING = {
    "upright": "",
    "upside_down": "",
    "mirrored": "its zone columns run the other way (mirrored image)",
    "flipped": "its zone rows run the other way",
}
"""What each orientation means for the chip's grid, in words (empty: nothing to explain)."""


@dataclass(frozen=True)
class ZoneLayout:
    """Which way a sensor's rows and columns run, and how wide its zones are."""

    rows_reversed: bool = False
    columns_reversed: bool = False
    fov_scale: float = 1.0

    @classmethod
    def named(cls, orientation: str, fov_scale: float = 1.0) -> ZoneLayout:
        """The layout of one of :data:`ORIENTATIONS` (ValueError naming them otherwise)."""
        if orientation not in _FLAGS:
            raise ValueError(f"orientation must be one of {', '.join(ORIENTATIONS)}, "
                             f"got {orientation!r}")
        rows, cols = _FLAGS[orientation]
        return cls(rows, cols, fov_scale)

    @property
    def orientation(self) -> str:
        """The name of the discrete part (``upright``, ``upside_down``, ...)."""
        for name, flags in _FLAGS.items():
            if flags == (self.rows_reversed, self.columns_reversed):
                return name
        raise AssertionError("unreachable")

    @property
    def is_identity(self) -> bool:
        return not self.rows_reversed and not self.columns_reversed and self.fov_scale == 1.0

    def permutation(self, resolution: int) -> NDArray[np.intp]:
        """Upright zone index whose direction chip zone ``k`` has, shape (resolution,)."""
        return _permutation(resolution, self.rows_reversed, self.columns_reversed)

    def angles_deg(self, resolution: int) -> tuple[FloatArray, FloatArray, float]:
        """Azimuth and elevation of every chip zone's centre (degrees, chip order) and the
        half width of a zone, all scaled by ``fov_scale``."""
        az, el = zone_angles_deg(resolution)
        perm = self.permutation(resolution)
        s = self.fov_scale
        return az[perm] * s, el[perm] * s, zone_pitch_deg(resolution) / 2.0 * s

    def to_dict(self) -> dict[str, object]:
        return {"orientation": self.orientation, "fov_scale": round(self.fov_scale, 5)}


@lru_cache(maxsize=16)
def _permutation(resolution: int, rows: bool, cols: bool) -> NDArray[np.intp]:
    n = grid_size(resolution)
    grid = np.arange(resolution).reshape(n, n)
    if rows:
        grid = grid[::-1]
    if cols:
        grid = grid[:, ::-1]
    out = np.ascontiguousarray(grid.ravel()).astype(np.intp)
    out.setflags(write=False)
    return out


UPRIGHT = ZoneLayout()


def header_layout(mirrored: bool) -> ZoneLayout:
    """The layout a sensor's ``mirrored`` setting states (its roll stays in the pose)."""
    return ZoneLayout(columns_reversed=bool(mirrored))


def wrap_deg(angle: float) -> float:
    """An angle in (-180, 180] degrees (the configuration's range for ``roll_deg``)."""
    return 180.0 - (180.0 - angle) % 360.0


def header_setting(layout: ZoneLayout, roll_deg: float) -> tuple[float, bool]:
    """The ``(roll_deg, mirrored)`` whose pose gives the zone directions of ``layout``
    turned by ``roll_deg``: a layout with its rows reversed carries a 180 deg turn, one
    with exactly one axis reversed a mirror (fov_scale is not a setting)."""
    mirrored = layout.rows_reversed != layout.columns_reversed
    return wrap_deg(roll_deg + (180.0 if layout.rows_reversed else 0.0)), mirrored


def _deg(value: float) -> str:
    text = f"{value:.1f}"
    return text[:-2] if text.endswith(".0") else text


def advice(layout: ZoneLayout, roll_deg: float, header_roll_deg: float,
           header_mirrored: bool) -> str | None:
    """What to set so that a sensor configured with ``header_roll_deg`` and
    ``header_mirrored`` gets ``layout`` turned by ``roll_deg`` (e.g. ``"set roll_deg = 180
    and mirrored = true"``), or None when its setting already does."""
    roll, mirrored = header_setting(layout, roll_deg)
    changes = []
    if abs(wrap_deg(roll - header_roll_deg)) > 0.05:
        changes.append(f"roll_deg = {_deg(roll)}")
    if mirrored != bool(header_mirrored):
        changes.append(f"mirrored = {'true' if mirrored else 'false'}")
    return "set " + " and ".join(changes) if changes else None

