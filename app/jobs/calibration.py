"""The calibration wizard's jobs: capture frames at a spot, and fit the calibration.

``calibration-capture`` collects about two seconds of frame pairs with the target on one
known spot (or the frame empty) into the wizard's session; ``calibration-fit`` fits and
scores what was captured (``app.calibration.fit``, in a worker thread: seconds of least
squares must not hold the event loop) and keeps the result in the session, to be applied
only when the user accepts it (``POST /api/calibration/apply``). Neither runs beside a
background capture: both need the scene as the user set it up.
"""

from __future__ import annotations

import asyncio
import secrets
from collections.abc import Mapping
from typing import Any

from app.calibration.control import CalibrationControl
from app.calibration.fit import fit_spots
from app.jobs.manager import JobContext, JobFailed, JobKind
from app.service.acquisition import Acquisition
from app.service.control import ControlError

CAPTURE = "calibration-capture"
FIT = "calibration-fit"
CAPTURE_SECONDS = 2.0
MIN_CAPTURE_PAIRS = 10


def capture_pairs(ranging_hz: int) -> int:
    """Pairs per spot: two seconds of frames, at least ten."""
    return max(MIN_CAPTURE_PAIRS, round(CAPTURE_SECONDS * ranging_hz))


def calibration_kinds(acq: Acquisition, control: CalibrationControl) -> list[JobKind]:
    """The wizard's two job kinds over this service's acquisition and calibration."""

    def prepare_capture(params: Mapping[str, Any]) -> dict[str, Any]:
        session = control.require_session()
        label = params.get("spot")
        if label is not None:
            try:
                spot = session.spot(str(label))
            except KeyError:
                raise ControlError(f"no spot {label!r} in this session: choose one of "
                                   f"{', '.join(s.label for s in session.spots)} (or null for "
                                   "the empty frame)", status=422,
                                   fields={"spot": "not in the session"}) from None
            label = spot.label
        if acq.paused:
            raise ControlError("paused: resume (POST /api/resume) before capturing",
                               status=409)
        return {"session": session.id, "spot": label,
                "pairs": capture_pairs(acq.settings.ranging_hz)}

    async def capture(ctx: JobContext) -> dict[str, Any]:
        label, wanted = ctx.params["spot"], int(ctx.params["pairs"])
        what = "the empty frame" if label is None else f"the target on {label}"
        ctx.progress(0.0, f"capturing {what}: {wanted} frame pairs")

        def on_pair(n: int, total: int) -> None:
            ctx.progress(n / total, f"{what}: frame pair {n} of {total}")

        try:
            pairs = await acq.collect_pairs(wanted, on_pair=on_pair)
        except TimeoutError:
            raise JobFailed("too few frames arrived; is any sensor delivering? (GET "
                            "/api/health)", error="no_frames") from None
        session = control.session
        if session is None or session.id != ctx.params["session"]:
            raise JobFailed("the calibration session was restarted during the capture",
                            error="conflict")
        session.store(label, pairs)
        per_sensor = {sid: sum(1 for p in pairs if p.get(sid) is not None)
                      for sid in sorted({k for p in pairs for k in p})}
        return {"spot": label, "pairs": len(pairs), "frames": per_sensor}

    def prepare_fit(params: Mapping[str, Any]) -> dict[str, Any]:
        session = control.require_session()
        missing = session.ready_to_fit()
        if missing is not None:
            raise ControlError(missing, status=409)
        return {"session": session.id}

    async def fit(ctx: JobContext) -> dict[str, Any]:
        session = control.require_session()
        if session.id != ctx.params["session"]:
            raise JobFailed("the calibration session was restarted", error="conflict")
        loop = asyncio.get_running_loop()

        def progress(fraction: float, message: str) -> None:  # from the worker thread
            loop.call_soon_threadsafe(ctx.progress, fraction, message)

        spots = session.spots_captured()
        by_spot = {(s.x_mm, s.y_mm): session.captured[s.label] for s in spots}
        empty = list(session.empty)
        rig = acq.rig
        try:
            outcome = await asyncio.to_thread(fit_spots, rig, empty, by_spot,
                                              progress=progress)
        except ValueError as exc:
            raise JobFailed(f"cannot fit: {exc}", error="invalid") from None
        result = outcome.to_dict()
        for entry, spot in zip(result["spots"], spots, strict=True):
            entry["label"] = spot.label
        result["fit_id"] = secrets.token_hex(6)
        result["used_empty_frame"] = bool(empty)
        if session is control.session:
            session.fit = result
            session.fit_calibration = outcome.calibration
        return result

    return [JobKind(CAPTURE, capture, prepare=prepare_capture,
                    exclusive_with=frozenset({"background", FIT})),
            JobKind(FIT, fit, prepare=prepare_fit, exclusive_with=frozenset({CAPTURE}))]
