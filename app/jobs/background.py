"""The ``background`` job: learn the empty scene from about a second of frames, persist it.

It takes ``max(5, ranging_hz)`` fresh frame pairs (one per ranging period: about a second
at 15 Hz, five seconds at 1 Hz), so it runs as a job: the request that starts it answers at
once and the progress follows each pair. A new kind follows the same pattern: a body that
awaits its work and reports progress, a ``prepare`` that refuses at once what cannot
work, and ``JobManager.register``.
"""

from __future__ import annotations

import asyncio
from collections.abc import Mapping
from typing import Any

from app.jobs.manager import JobContext, JobFailed, JobKind
from app.service.acquisition import Acquisition
from app.service.control import ControlError
from app.service.state_store import StateStore

KIND = "background"
LEARN_SHARE = 0.9
"""The share of the progress bar that collecting frames takes (learning and saving: the rest)."""


def background_kind(acq: Acquisition, store: StateStore) -> JobKind:
    """The background capture over this service's acquisition and state directory."""

    def prepare(params: Mapping[str, Any]) -> dict[str, Any]:
        if acq.paused:
            raise ControlError("paused: resume (POST /api/resume) before capturing the "
                               "background", status=409)
        return {"pairs": acq.background_pairs(), "resolution": acq.settings.resolution}

    async def run(ctx: JobContext) -> dict[str, Any]:
        wanted = int(ctx.params["pairs"])
        ctx.progress(0.0, f"collecting {wanted} frame pairs of the empty scene")

        def on_pair(n: int, total: int) -> None:
            ctx.progress(LEARN_SHARE * n / total, f"frame pair {n} of {total}")

        try:
            model = await acq.capture_background(wanted, on_pair=on_pair)
        except TimeoutError:
            raise JobFailed("too few frames arrived to learn the background; is any sensor "
                            "delivering? (GET /api/health)", error="no_frames") from None
        ctx.progress(LEARN_SHARE, "saving the background model")
        resolution = acq.settings.resolution
        path = await asyncio.to_thread(store.save_background, resolution, model.to_dict())
        sensors = sorted(getattr(model, "sensors", {}) or {})
        ctx.progress(1.0, f"background saved for {', '.join(sensors) or 'no sensor'}")
        return {"saved": True, "resolution": resolution, "sensors": sensors,
                "file": path.name}

    return JobKind(KIND, run, prepare=prepare)
