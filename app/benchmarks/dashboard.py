"""The dashboard's server side: what the latency field costs per send, and how long the
calibration wizard's fit job takes.

* ``latency_field``: ``server_latency_ms`` is appended to the frame message encoded once per
  snapshot, once per client and send (a copy of the text, no re-encoding): median / p95 per
  send for a 4x4 and an 8x8 message, and the message sizes.
* ``calibration_fit``: the wizard's fit (``app.calibration.fit.fit_spots``) on what it
  captures: the empty frame and five spots, 30 frame pairs each (two seconds at 15 Hz),
  4x4, the simulator's ideal physics; seconds for the fit with the leave-one-out scores
  (the job's length) and without them.
"""

from __future__ import annotations

import time

from app.benchmarks.framework import BenchOptions, Figures, benchmark, time_call

PAIRS = 30


def _frame_text(resolution: int) -> str:
    from app.service.snapshot import SensorHealth, Snapshot
    from app.web import serialize
    from drivers.sim.scene import Scene
    from tracking.geometry import Rig
    from tracking.result import TrackResult

    rig = Rig.paper()
    rig = Rig(sensors=rig.sensors, resolution=resolution, target_radius_mm=50.0)
    scene = Scene.paper_rig(target_xy_mm=(470.0, 500.0))
    frames = {s.id: scene.measure(s.id, resolution, 1.0, seq=1) for s in rig.sensors}
    result = TrackResult(t_s=1.0, estimator="best", valid=True, x_mm=470.0, y_mm=500.0,
                         sigma_mm=10.0)
    snap = Snapshot(seq=1, t_s=1.0, wall_time=time.time(), mode="sim", rig=rig,
                    frames=dict(frames), result=result,
                    trail_mm=tuple((470.0 + i, 500.0) for i in range(100)),
                    health={s.id: SensorHealth(s.id, "ok") for s in rig.sensors})
    return serialize.dumps(serialize.frame_message(snap)).decode()


@benchmark("dashboard")
def dashboard(options: BenchOptions) -> Figures:
    """Latency field per WebSocket send; the calibration wizard's fit job."""
    from app.calibration.fit import fit_spots
    from app.calibration.session import default_spots
    from app.web.ws import with_latency
    from drivers.sim.scene import Scene
    from tracking.frames import ZoneFrame
    from tracking.geometry import Rig

    out: Figures = {}
    repeats = 200 if options.quick else 2000
    for resolution, name in ((16, "4x4"), (64, "8x8")):
        text = _frame_text(resolution)

        def append(text: str = text) -> str:
            return with_latency(text, 0.0042)

        out[f"latency_field_{name}"] = {"message_bytes": len(text),
                                        **time_call(append, repeats=repeats)}
    rig = Rig.paper()
    spots = default_spots(rig)
    empty_scene = Scene.paper_rig(physics="ideal")
    empty: list[dict[str, ZoneFrame | None]] = [
        {s.id: empty_scene.measure(s.id, 16, k / 15, seq=k) for s in rig.sensors}
        for k in range(PAIRS)]
    by_spot: dict[tuple[float, float], list[dict[str, ZoneFrame | None]]] = {}
    for spot in spots:
        scene = Scene.paper_rig(target_xy_mm=(spot.x_mm, spot.y_mm), physics="ideal")
        by_spot[(spot.x_mm, spot.y_mm)] = [
            {s.id: scene.measure(s.id, 16, k / 15, seq=k) for s in rig.sensors}
            for k in range(PAIRS)]
    fit: Figures = {"spots": len(spots), "pairs_per_spot": PAIRS, "resolution": 16}
    for left_out in (False, True):
        started = time.perf_counter()
        outcome = fit_spots(rig, empty, by_spot, left_out=left_out)
        key = "with_left_out_s" if left_out else "fit_only_s"
        fit[key] = round(time.perf_counter() - started, 2)
        if left_out:
            fit["left_out_rms_mm"] = (None if outcome.left_out_rms_mm is None
                                      else round(outcome.left_out_rms_mm, 1))
            fit["accepted"] = outcome.accepted
    out["calibration_fit"] = fit
    return out
