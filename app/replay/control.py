"""What ``GET``/``PUT /api/replay`` do: read and change a running replay's pace and place.

Pausing is the service's own pause (the sources stop and the last snapshot stays); speed
and seek act on the :class:`ReplayTimeline` the replay's sources share. A seek also forgets
the track (the target would otherwise seem to jump) and, when the recording had already
played to its end, opens the sources again so it plays on from the new place.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from app.service.acquisition import Acquisition
from app.service.control import ControlError, Controller
from app.service.sources import ReplayTimeline

MIN_SPEED = 0.05
MAX_SPEED = 20.0


def find_timeline(acq: Acquisition) -> ReplayTimeline | None:
    """The timeline of a replay's sources (None for chips and the simulator)."""
    for runner in acq.runners.values():
        timeline = getattr(runner.source, "timeline", None)
        if isinstance(timeline, ReplayTimeline):
            return timeline
    return None


class ReplayControl:
    """The replay controls over one service (refused with 409 when it is not a replay)."""

    def __init__(self, acq: Acquisition, controller: Controller) -> None:
        self.acq = acq
        self.controller = controller
        self.timeline = find_timeline(acq)

    def _require(self) -> ReplayTimeline:
        if self.timeline is None:
            raise ControlError(f"not a replay (mode {self.acq.mode}): start the service with "
                               "'tof-tracker serve --replay FILE' to use the replay controls")
        return self.timeline

    def state(self) -> dict[str, Any]:
        timeline = self._require()
        return {"file": timeline.path.name, "position_s": round(timeline.position_s, 3),
                "duration_s": round(timeline.duration_s, 3), "speed": timeline.speed,
                "paused": self.acq.paused, "loop": timeline.loop,
                "ended": bool(timeline.ended)}

    async def update(self, patch: Mapping[str, Any]) -> dict[str, Any]:
        """Apply ``speed``, ``position_s`` and ``paused`` (each optional), all or none."""
        timeline = self._require()
        speed, position_s = patch.get("speed"), patch.get("position_s")
        if speed is not None and not MIN_SPEED <= speed <= MAX_SPEED:
            raise ControlError(f"speed = {speed}: choose {MIN_SPEED:g}-{MAX_SPEED:g}",
                               status=422, fields={"speed": f"{MIN_SPEED:g}-{MAX_SPEED:g}"})
        if position_s is not None and not 0 <= position_s <= timeline.duration_s:
            message = (f"position_s = {position_s}: the recording lasts "
                       f"{timeline.duration_s:.3f} s")
            raise ControlError(message, status=422, fields={"position_s": message})
        paused = patch.get("paused")
        if paused and not self.acq.paused:  # pause first: a seek then stays where it went
            await self.controller.pause()
        if speed is not None:
            timeline.set_speed(float(speed))
        if position_s is not None:
            had_ended = bool(timeline.ended)
            timeline.seek(float(position_s))
            await self.acq.reset_track()
            if had_ended:
                self.acq.restart_sources()
        if paused is False and self.acq.paused:
            await self.controller.resume()
        return self.state()
