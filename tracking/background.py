"""The static scene (frame boards, floor) each zone sees when no target is there.

A zone that reports about its background distance sees the frame or the floor, not the
target; the estimator drops it with reason ``background``. The model is learned either

* on request from frames of the empty scene (:meth:`BackgroundModel.capture`): per zone, a
  low percentile of the distances it reported (so noise does not leave gaps), or "nothing"
  when the zone rarely saw any target; or
* online (:meth:`BackgroundModel.observe`): per zone, a slow average of the *far* returns.
  Returns nearer than the background are the target and are ignored, unless the same near
  return persists for ``absorb_s`` seconds (a chair moved into view becomes background).

It is plain data (``to_dict`` / ``from_dict``), so the service can persist it across
restarts; it does no I/O itself.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tracking.frames import ZoneFrame

FloatArray = NDArray[np.float64]

FORMAT_VERSION = 1


def background_tolerance_mm(background_mm: FloatArray) -> FloatArray:
    """How much nearer than its background a return must be to count as foreground.

    40 mm plus 4 % of the range: above the chip's ranging noise (about 1-3 % sigma) and
    well below a 100 mm cylinder's depth in front of the boards behind it.
    """
    return 40.0 + 0.04 * np.asarray(background_mm, dtype=np.float64)


@dataclass
class _ZoneState:
    """Per-sensor arrays (resolution,): background (nan unknown, inf nothing), counts."""

    distance_mm: FloatArray
    seen: NDArray[np.int64]
    near_s: FloatArray
    near_mm: FloatArray


@dataclass
class BackgroundModel:
    """Per sensor, per zone background distance (mm); ``inf`` = the zone sees nothing."""

    min_observations: int = 20
    rate: float = 0.05
    absorb_s: float = 300.0
    sensors: dict[str, _ZoneState] = field(default_factory=dict)
    _last_t: dict[str, float] = field(default_factory=dict, repr=False)
    _version: int = field(default=0, repr=False, compare=False)
    _limits: dict[str, tuple[int, FloatArray | None]] = field(default_factory=dict, repr=False,
                                                              compare=False)
    _unseen: dict[str, tuple[int, NDArray[np.bool_] | None]] = field(
        default_factory=dict, repr=False, compare=False)

    # --- queries -------------------------------------------------------------------
    def is_learned(self, sensor_id: str) -> bool:
        """True when this sensor has a usable background for most zones."""
        state = self.sensors.get(sensor_id)
        return state is not None and \
            2 * np.count_nonzero(state.seen >= self.min_observations) >= state.seen.shape[0]

    def background_mask(self, frame: ZoneFrame) -> NDArray[np.bool_]:
        """Zones of ``frame`` whose return is (about) the learned background, shape (Z,)."""
        state = self.sensors.get(frame.sensor_id)
        if state is None or state.distance_mm.shape[0] != frame.resolution:
            return np.zeros(frame.resolution, dtype=bool)
        bg = state.distance_mm
        known = np.isfinite(bg) & (state.seen >= self.min_observations)
        with np.errstate(invalid="ignore"):
            near_bg = frame.distance_mm >= bg - background_tolerance_mm(bg)
        return np.asarray(known & near_bg)

    def near_limit_mm(self, sensor_id: str, resolution: int) -> FloatArray | None:
        """Per zone, the distance from which a return is background (inf: never), or None
        while this sensor is not learned; shape (resolution,), read-only.

        ``frame.distance_mm >= near_limit_mm(...)`` is :meth:`background_mask` for a learned
        sensor, as one comparison: the estimator calls this every frame, so it is cached
        until the model learns something (:meth:`observe`, :meth:`capture`, :meth:`clear`).
        """
        cached = self._limits.get(sensor_id)
        if cached is not None and cached[0] == self._version and (
                cached[1] is None or cached[1].shape[0] == resolution):
            return cached[1]
        limit: FloatArray | None = None
        state = self.sensors.get(sensor_id)
        if self.is_learned(sensor_id) and state is not None:
            if state.distance_mm.shape[0] != resolution:
                limit = np.full(resolution, np.inf)
            else:
                bg = state.distance_mm
                known = np.isfinite(bg) & (state.seen >= self.min_observations)
                safe = np.where(known, bg, 0.0)
                limit = np.where(known, safe - background_tolerance_mm(safe), np.inf)
            limit.setflags(write=False)
        self._limits[sensor_id] = (self._version, limit)
        return limit

    def unseen(self, sensor_id: str, resolution: int) -> NDArray[np.bool_] | None:
        """Zones whose empty scene has never been seen (a target stood in them since the
        first frame), shape (resolution,), read-only; None when there are none (cached
        like :meth:`near_limit_mm`). An object there may be part of the scene."""
        cached = self._unseen.get(sensor_id)
        if cached is not None and cached[0] == self._version:
            return cached[1]
        state = self.sensors.get(sensor_id)
        mask: NDArray[np.bool_] | None = None
        if state is not None and state.distance_mm.shape[0] == resolution:
            found = np.isnan(state.distance_mm)
            if found.any():
                mask = found
                mask.setflags(write=False)
        self._unseen[sensor_id] = (self._version, mask)
        return mask

    def distances(self, sensor_id: str) -> FloatArray | None:
        """The background distances of one sensor (nan unknown, inf nothing)."""
        state = self.sensors.get(sensor_id)
        return None if state is None else state.distance_mm.copy()

    # --- learning ------------------------------------------------------------------
    def capture(self, frames: Iterable[Mapping[str, ZoneFrame | None] | ZoneFrame]) -> None:
        """Learn the background from frames of the empty scene (replaces what was known).

        ``frames`` holds frame dicts (as the pipeline receives them) or single frames. A zone
        that saw a valid return in at least 20 % of its frames gets the 10th percentile of
        those distances; the others see nothing (``inf``).
        """
        per_sensor: dict[str, list[ZoneFrame]] = {}
        for item in frames:
            group = [item] if isinstance(item, ZoneFrame) else list(item.values())
            for frame in group:
                if frame is not None:
                    per_sensor.setdefault(frame.sensor_id, []).append(frame)
        if not per_sensor:
            raise ValueError("capture needs at least one frame of the empty scene")
        self._version += 1
        for sensor_id, items in per_sensor.items():
            sizes = {f.resolution for f in items}
            if len(sizes) != 1:
                raise ValueError(f"sensor {sensor_id!r}: frames mix resolutions {sorted(sizes)}")
            dist = np.stack([f.distance_mm for f in items])
            valid = np.stack([f.nb_target_detected > 0 for f in items])
            frac = valid.mean(axis=0)
            masked = np.where(valid, dist, np.nan)
            with np.errstate(all="ignore"):
                low = np.nanpercentile(np.where(valid.any(axis=0), masked, 0.0), 10, axis=0) \
                    if masked.size else np.full(dist.shape[1], np.nan)
            bg = np.where(frac >= 0.2, low, np.inf)
            n = dist.shape[1]
            self.sensors[sensor_id] = _ZoneState(
                bg.astype(np.float64), np.full(n, max(len(items), self.min_observations)),
                np.zeros(n), np.zeros(n))

    def observe(self, frame: ZoneFrame, target: NDArray[np.bool_] | None = None) -> None:
        """Online learning from one frame (call for every frame, target or not).

        ``target`` (resolution,) marks the zones that see the tracked target: they learn
        nothing (a target standing still, or placed before the service started, must not
        become background), except that a return staying put there for ``absorb_s``
        becomes background like any other near return.

        Runs for every frame until a background is captured, so it is written as few whole-
        array operations (no masked gathers); comparisons with unknown (nan) backgrounds
        are simply False.
        """
        self._version += 1
        n = frame.distance_mm.shape[0]
        state = self.sensors.get(frame.sensor_id)
        if state is None or state.distance_mm.shape[0] != n:
            state = _ZoneState(np.full(n, np.nan), np.zeros(n, dtype=np.int64), np.zeros(n),
                               np.zeros(n))
            self.sensors[frame.sensor_id] = state
        last = self._last_t.get(frame.sensor_id)
        dt = 0.0 if last is None else min(max(frame.t_s - last, 0.0), 1.0)
        self._last_t[frame.sensor_id] = frame.t_s
        valid = frame.nb_target_detected > 0
        d = frame.distance_mm
        bg = state.distance_mm
        unknown = np.isnan(bg)
        finite = np.isfinite(bg)
        known_mm = np.where(finite, bg, 0.0)
        tol = background_tolerance_mm(known_mm)
        far = valid & (unknown | (d >= bg - tol))
        if target is not None:
            far &= ~target
        near = valid ^ far  # valid and not far
        # A zone that keeps seeing nothing learns "nothing" (inf): a later return there is
        # foreground, not a new background.
        nothing = ~valid if target is None else ~(valid | target)
        np.copyto(bg, np.inf, where=nothing & unknown)
        # Far returns: the first one sets the background, later ones move it slowly.
        np.copyto(bg, d, where=far & unknown)
        np.copyto(bg, known_mm + self.rate * (d - known_mm), where=far & finite)
        state.seen += (nothing & np.isposinf(bg)) | (far & np.isfinite(bg))
        # A near return that stays put for absorb_s becomes the new background.
        same = near & (np.abs(d - state.near_mm) < tol)
        state.near_s = np.where(same, state.near_s + dt, 0.0)
        state.near_mm = np.where(near ^ same, d, state.near_mm)  # near, not the same one
        absorb = state.near_s >= self.absorb_s
        if absorb.any():
            np.copyto(bg, d, where=absorb)
            np.copyto(state.near_s, 0.0, where=absorb)

    def clear(self) -> None:
        """Forget everything (the next frames start learning again)."""
        self.sensors.clear()
        self._last_t.clear()
        self._version += 1

    # --- persistence ---------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data (``inf`` and ``nan`` written as null with a kind list)."""
        out: dict[str, Any] = {"version": FORMAT_VERSION,
                               "min_observations": self.min_observations,
                               "rate": self.rate, "absorb_s": self.absorb_s, "sensors": {}}
        for sid, st in self.sensors.items():
            out["sensors"][sid] = {
                "distance_mm": [None if not np.isfinite(v) else round(float(v), 2)
                                for v in st.distance_mm],
                "nothing": [bool(np.isposinf(v)) for v in st.distance_mm],
                "seen": [int(v) for v in st.seen],
            }
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BackgroundModel:
        """Inverse of :meth:`to_dict`; ValueError naming the bad field otherwise."""
        if data.get("version") != FORMAT_VERSION:
            raise ValueError(f"background model version {data.get('version')!r} is not "
                             f"{FORMAT_VERSION}; capture the background again")
        model = cls(min_observations=int(data.get("min_observations", 20)),
                    rate=float(data.get("rate", 0.05)),
                    absorb_s=float(data.get("absorb_s", 300.0)))
        for sid, st in dict(data.get("sensors", {})).items():
            try:
                raw = st["distance_mm"]
                nothing = st.get("nothing", [False] * len(raw))
                seen = np.asarray(st.get("seen", [model.min_observations] * len(raw)),
                                  dtype=np.int64)
            except (KeyError, TypeError) as exc:
                raise ValueError(f"background sensor {sid!r}: missing field {exc}") from None
            if len(raw) not in (16, 64) or len(nothing) != len(raw) or len(seen) != len(raw):
                raise ValueError(f"background sensor {sid!r}: need 16 or 64 zones of "
                                 "distance_mm, nothing and seen")
            dist = np.array([np.inf if no else (np.nan if v is None else float(v))
                             for v, no in zip(raw, nothing, strict=True)])
            n = len(raw)
            model.sensors[sid] = _ZoneState(dist, seen, np.zeros(n), np.zeros(n))
        return model
