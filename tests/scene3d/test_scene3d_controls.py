"""Panel controls reach the service through its controller, on the service's own loop, as a
browser would drive them (viser's wire protocol); with a write token they are not offered."""

from __future__ import annotations

import asyncio
import threading

import pytest
from scene3d_support import RecordingController, ViserProtocolClient, wait_until
from scene3d_synth import scene_snapshot

from app.config import Settings, _bare_settings
from app.scene3d.server import AUTH_NOTE, Scene3D


async def _wait_for(predicate: object, timeout_s: float = 10.0) -> bool:
    return await asyncio.to_thread(wait_until, predicate, timeout_s)  # type: ignore[arg-type]


async def test_controls_call_the_controller_on_its_loop(settings: Settings) -> None:
    controller = RecordingController(loop=asyncio.get_running_loop())
    scene = Scene3D(settings, settings.rig(), controller, host="127.0.0.1", port=0,
                    draw_without_viewers=True)
    await asyncio.to_thread(scene.start)
    try:
        gui = scene._gui
        async with ViserProtocolClient(scene.port) as client:
            assert await _wait_for(lambda: len(scene.server.get_clients()) == 1)
            await client.gui_update(gui["estimator"], "paper")
            await client.gui_update(gui["pause"], True)
            await client.gui_update(gui["capture"], True)
            calls = await controller.wait_calls(3)
        assert [(c.name, c.args) for c in calls] == [
            ("set_estimator", ("paper",)), ("set_paused", (True,)), ("capture_background", ())]
        loop_thread = threading.get_ident()  # this test runs on the controller's loop
        assert all(c.on_controller_loop and c.thread_id == loop_thread for c in calls)
    finally:
        await asyncio.to_thread(scene.stop)


async def test_service_state_shows_in_panel_without_calling_back(settings: Settings) -> None:
    """A snapshot saying 'paused' / estimator 'paper' (e.g. set over REST) updates the
    widgets; that must not be mistaken for a viewer's click and sent back."""
    controller = RecordingController(loop=asyncio.get_running_loop())
    scene = Scene3D(settings, settings.rig(), controller, host="127.0.0.1", port=0,
                    draw_without_viewers=True)
    await asyncio.to_thread(scene.start)
    try:
        rig = scene.nodes.rig
        snap = scene_snapshot(rig, (400.0, 400.0))
        snap.meta["estimator"] = "paper"
        object.__setattr__(snap, "paused", True)
        scene.publish(snap)
        gui = scene._gui
        assert await _wait_for(lambda: gui["pause"].value is True
                               and gui["estimator"].value == "paper")
        assert "x 400 mm, y 400 mm" in gui["status"].content
        assert "paused" in gui["status"].content
        await asyncio.sleep(0.2)  # give any (wrong) round trip time to arrive
        assert controller.calls == []
    finally:
        await asyncio.to_thread(scene.stop)


async def test_failed_action_is_reported_in_the_panel(settings: Settings) -> None:
    class Refusing(RecordingController):
        async def set_estimator(self, name: str) -> dict[str, str]:
            raise ValueError(f"estimator {name!r} is not available")

    controller = Refusing(loop=asyncio.get_running_loop())
    scene = Scene3D(settings, settings.rig(), controller, host="127.0.0.1", port=0,
                    draw_without_viewers=True)
    await asyncio.to_thread(scene.start)
    try:
        async with ViserProtocolClient(scene.port) as client:
            assert await _wait_for(lambda: len(scene.server.get_clients()) == 1)
            await client.gui_update(scene._gui["estimator"], "paper")
            assert await _wait_for(lambda: scene.last_action_error is not None)
        assert scene.last_action_error == "estimator paper: estimator 'paper' is not available"
        scene.publish(scene_snapshot(scene.nodes.rig, None))
        assert await _wait_for(lambda: "last action failed" in scene._gui["status"].content)
    finally:
        await asyncio.to_thread(scene.stop)


@pytest.mark.parametrize("auth_token", ["s3cret-token"])
async def test_with_a_token_the_panel_offers_no_state_changes(auth_token: str) -> None:
    settings = _bare_settings(auth_token=auth_token)
    controller = RecordingController(loop=asyncio.get_running_loop(), auth_required=True)
    scene = Scene3D(settings, settings.rig(), controller, host="127.0.0.1", port=0,
                    draw_without_viewers=True)
    await asyncio.to_thread(scene.start)
    try:
        gui = scene._gui
        assert "estimator" not in gui and "pause" not in gui and "capture" not in gui
        assert gui["note"].content == AUTH_NOTE
        assert "trail" in gui and "rays" in gui  # the view's own options stay
        scene.publish(scene_snapshot(scene.nodes.rig, (500.0, 300.0)))
        assert await _wait_for(lambda: scene.nodes.target.visible)  # the view stays live
    finally:
        await asyncio.to_thread(scene.stop)
