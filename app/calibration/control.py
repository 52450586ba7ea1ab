"""The running calibration and the wizard's session: start a session, apply a fit, undo.

A calibration applied from the dashboard is written to ``<state dir>/calibration.toml``
(the ``tof-tracker calibrate`` format) and used again after a restart when neither
``--calibration`` nor ``calibration_path`` names one. Applying rebuilds the tracking
pipeline with the corrected rig, between two frame pairs; undoing goes back to the
calibration the service started with (or none).
"""

from __future__ import annotations

import asyncio
import logging
import os
import time
from collections.abc import Awaitable, Callable, Sequence
from pathlib import Path
from typing import Any, Literal

from app.calibration.session import CalibrationSession, Spot, default_spots
from app.calibration_file import dumps as calibration_toml
from app.service.control import ControlError
from tracking.calibration import Calibration
from tracking.geometry import Rig

log = logging.getLogger(__name__)

CALIBRATION_FILE = "calibration.toml"
Source = Literal["none", "start", "dashboard"]


def load_saved(state_dir: Path) -> Calibration | None:
    """The calibration the dashboard saved, or None (absent or unreadable: logged)."""
    path = state_dir / CALIBRATION_FILE
    if not path.is_file():
        return None
    from app.calibration_file import load_calibration
    from app.errors import CliError

    try:
        return load_calibration(path)
    except CliError as exc:
        log.warning("ignoring the dashboard's calibration: %s", exc)
        return None


class CalibrationControl:
    """What ``/api/calibration`` changes: the session, and the calibration in use."""

    def __init__(self, state_dir: Path, rig: Callable[[], Rig],
                 rebuild: Callable[[], Awaitable[None]], *, started_with: Calibration | None,
                 mode: str) -> None:
        self.path = state_dir / CALIBRATION_FILE
        self._rig = rig
        self._rebuild = rebuild
        self.mode = mode
        self.started_with = started_with
        self.current: Calibration | None = started_with
        self.source: Source = "none" if started_with is None else "start"
        self.applied_at: float | None = None
        if started_with is None and mode != "replay":
            saved = load_saved(state_dir)
            if saved is not None:
                self.current, self.source = saved, "dashboard"
                self.applied_at = self.path.stat().st_mtime
                log.info("using the calibration applied from the dashboard (%s)", self.path)
        self.session: CalibrationSession | None = None
        self.listeners: list[Callable[[], None]] = []
        """Told after every apply or undo (the service re-announces the rig)."""

    def _require_live(self) -> None:
        if self.mode == "replay":
            raise ControlError("a replay takes its rig from the recording: calibrate it with "
                               "'tof-tracker calibrate FILE --out CAL.toml' and replay with "
                               "--calibration CAL.toml", status=409)

    def new_session(self, spots: Sequence[Spot] | None = None) -> CalibrationSession:
        """Start over: a new plan of spots (default: five spread over the frame)."""
        self._require_live()
        plan = list(spots) if spots else default_spots(self._rig())
        labels = [s.label for s in plan]
        if len(set(labels)) != len(labels):
            raise ControlError("two spots share a label: give each its own", status=422,
                               fields={"spots": "labels must differ"})
        self.session = CalibrationSession(plan)
        return self.session

    def require_session(self) -> CalibrationSession:
        if self.session is None:
            raise ControlError("no calibration session: start one (POST "
                               "/api/calibration/session)", status=409)
        return self.session

    async def apply(self, fit_id: str) -> None:
        """Use the session's fit ``fit_id`` from now on (and after a restart)."""
        self._require_live()
        session = self.require_session()
        fit = session.fit
        if fit is None or fit.get("fit_id") != fit_id:
            raise ControlError(f"no fit {fit_id!r} in this session (a new capture makes the "
                               "last fit out of date): run the fit again", status=409)
        if not fit.get("accepted"):
            raise ControlError("this fit was refused as implausible and cannot be applied: "
                               + "; ".join(fit.get("problems") or []), status=409)
        cal: Calibration = session.fit_calibration
        await asyncio.to_thread(self._save, cal, fit)
        self.current, self.source, self.applied_at = cal, "dashboard", time.time()
        await self._rebuild()
        log.info("calibration applied from the dashboard: %s", cal.to_dict())
        self._changed()

    async def undo(self) -> None:
        """Back to the calibration the service started with (or none); forgets the file."""
        self._require_live()
        if self.source != "dashboard":
            raise ControlError("no calibration applied from the dashboard to undo", status=409)
        await asyncio.to_thread(self.path.unlink, missing_ok=True)
        self.current = self.started_with
        self.source = "none" if self.started_with is None else "start"
        self.applied_at = None
        await self._rebuild()
        log.info("calibration from the dashboard undone")
        self._changed()

    def _save(self, cal: Calibration, fit: dict[str, Any]) -> None:
        text = calibration_toml(cal, comments=[
            "applied from the tof-tracker dashboard's calibration wizard",
            f"zone residual RMS before {fit.get('rms_before_mm')} mm, after "
            f"{fit.get('rms_after_mm')} mm; left out {fit.get('left_out_rms_mm')} mm"])
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".toml.tmp")
        try:
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, self.path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise ControlError(f"cannot save the calibration to {self.path}: "
                               f"{exc.strerror or exc}; nothing was applied",
                               status=503) from None

    def _changed(self) -> None:
        for listener in self.listeners:
            try:
                listener()
            except Exception:
                log.exception("calibration listener failed")

    def describe(self) -> dict[str, Any]:
        """``GET /api/calibration``: the calibration in use and the session."""
        return {
            "available": self.mode != "replay",
            "applied": {"source": self.source, "applied_at": self.applied_at,
                        "calibration": None if self.current is None
                        else self.current.to_dict(),
                        "file": str(self.path) if self.source == "dashboard" else None},
            "session": None if self.session is None else self.session.to_dict(),
        }
