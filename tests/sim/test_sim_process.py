"""``SceneProcess``: the scene rendered in a child process renders what the scene renders."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from drivers.sim.process import SceneProcess
from drivers.sim.scene import Scene
from tracking.frames import ZoneFrame

FIELDS = ("distance_mm", "target_status", "nb_target_detected", "range_sigma_mm",
          "signal_per_spad", "ambient_per_spad")


def _walking_scene() -> Scene:
    from drivers.sim.scenarios import make_scenario

    scene: Scene = make_scenario("walk").scene
    return scene


def _same(a: ZoneFrame, b: ZoneFrame) -> None:
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.fixture(scope="module")
def scene() -> Scene:
    return _walking_scene()


def test_frames_match_the_scene_and_the_next_one_is_ready_ahead(scene: Scene) -> None:
    # a sensor reading at 60 Hz, a skipped frame, a change of resolution and of target order
    requests = [("left", 16, 2.0 + k / 60, "strongest", k) for k in range(40)]
    requests += [("left", 16, 2.0 + k / 60, "strongest", k) for k in range(41, 60)]
    requests += [("left", 64, 3.0 + k / 15, "closest", k) for k in range(20)]
    requests += [("right", 64, 3.0 + k / 15, "closest", k) for k in range(20)]
    with SceneProcess(scene) as remote:
        for sensor, res, t, order, seq in requests:
            got = remote.measure(sensor, res, t, target_order=order, seq=seq)
            _same(got, scene.measure(sensor, res, t, target_order=order, seq=seq))
            assert got.sensor_id == sensor and got.resolution == res
        # every frame but the first of each run (and the one after the skip) was already
        # rendered when asked for
        assert remote.prefetch_hits >= len(requests) - 8


def test_a_bad_request_raises_the_scenes_own_error(scene: Scene) -> None:
    with SceneProcess(scene) as remote:
        with pytest.raises(ValueError, match="target_order"):
            remote.measure("left", 16, 1.0, target_order="nearest", seq=0)
        # and the child is still there for the next, good request
        _same(remote.measure("left", 16, 1.0, seq=1), scene.measure("left", 16, 1.0, seq=1))


def test_a_child_that_dies_is_replaced(scene: Scene) -> None:
    with SceneProcess(scene) as remote:
        remote.measure("left", 16, 1.0, seq=0)
        first = remote.pid
        assert first is not None
        os.kill(first, signal.SIGKILL)
        time.sleep(0.2)
        frames = []
        for k in range(1, 4):  # the request in flight may fail; the next ones succeed
            try:
                frames.append(remote.measure("left", 16, 1.0 + k / 60, seq=k))
            except RuntimeError as exc:
                assert "restarts" in str(exc)
        assert len(frames) >= 2
        assert remote.pid not in (None, first)
        _same(frames[-1], scene.measure("left", 16, 1.0 + 3 / 60, seq=3))


def test_close_stops_the_child_and_refuses_more_work(scene: Scene) -> None:
    remote = SceneProcess(scene)
    remote.measure("left", 16, 1.0, seq=0)
    pid = remote.pid
    remote.close()
    assert remote.pid is None
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # type: ignore[arg-type]
    with pytest.raises(RuntimeError, match="closed"):
        remote.measure("left", 16, 1.0, seq=1)
