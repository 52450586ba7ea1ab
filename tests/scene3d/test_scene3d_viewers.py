"""The publisher draws only while a browser has the 3D view open (the dashboard unloads a
hidden view, and then the Pi should spend nothing on it)."""

from __future__ import annotations

import asyncio
import time

from scene3d_support import ViserProtocolClient, wait_until
from scene3d_synth import snapshot

from app.config import Settings
from app.scene3d.server import Scene3D
from tracking.result import TrackResult


def _result(seq: int) -> TrackResult:
    return TrackResult(t_s=float(seq), estimator="best", valid=True, x_mm=300.0 + seq,
                       y_mm=400.0, sigma_mm=20.0, zones={})


def test_no_viewer_no_drawing_and_a_viewer_gets_the_next_snapshot(settings: Settings) -> None:
    scene = Scene3D(settings, settings.rig(), None, host="127.0.0.1", port=0)
    scene.start()
    try:
        rig = scene.nodes.rig
        for seq in range(1, 11):  # ten snapshots with nobody looking
            scene.publish(snapshot(rig, {}, _result(seq), seq=seq))
            time.sleep(0.02)
        assert wait_until(lambda: scene.skipped >= 1, timeout_s=5.0)
        assert scene.rendered == 0
        assert scene.status()["clients"] == 0

        async def view() -> None:
            async with ViserProtocolClient(scene.port):
                await asyncio.to_thread(wait_until, lambda: scene.status()["clients"] == 1)
                scene.publish(snapshot(rig, {}, _result(42), seq=42))
                await asyncio.to_thread(wait_until, lambda: scene.rendered >= 1)

        asyncio.run(view())
        # the viewer saw the newest snapshot: the target at x = 300 + 42 mm
        assert scene.rendered >= 1
        assert abs(scene.nodes.target.position[0] - 0.342) < 1e-6
        skipped_before = scene.skipped
        assert wait_until(lambda: scene.status()["clients"] == 0)
        scene.publish(snapshot(rig, {}, _result(50), seq=50))
        assert wait_until(lambda: scene.skipped > skipped_before, timeout_s=5.0)
    finally:
        scene.stop()
