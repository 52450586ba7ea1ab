"""The frame's boards and the floor are background, not a target."""

from __future__ import annotations

import json

import numpy as np

from tests.tracking.conftest import captured_background, sim_pair
from tracking import paper
from tracking.background import BackgroundModel
from tracking.best import BestEstimator
from tracking.geometry import Rig
from tracking.pipeline import Pipeline


def test_empty_frame_gives_no_target_while_the_paper_tracks_the_floor() -> None:
    # The empty rig: the floor fills the bottom rows and the boards the lowest sub-rays;
    # the paper's estimator triangulates their nearest returns, best says "no target".
    rig = Rig.paper(resolution=16)
    bg = captured_background(16, 10, noise=True)
    est = BestEstimator(rig)
    for k in range(10):
        frames = sim_pair(None, 16, k / 15.0, noise=True, seed=100 + k)
        assert paper.estimate(rig, frames, 0.0).valid  # the paper "sees" a target
        r = est.estimate(frames, 0.0, bg)
        assert not r.valid and r.x_mm is None and "no_target" in r.flags
        for expl in r.zones.values():
            assert set(expl.reasons) <= {"status", "background", "out_of_frame", "sigma"}


def test_background_marks_floor_and_board_zones_and_keeps_the_target() -> None:
    bg = captured_background(64)
    frames = sim_pair((450.0, 450.0), 64)
    left = frames["left"]
    assert left is not None
    mask = bg.background_mask(left)
    # Row 4 (just below the horizon) of the left sensor sees the right-hand board at
    # 0.9-1.3 m (their top edge is 20 mm above the optical centres) in the empty scene;
    # with the target at (450, 450) they still do and are background, its zones are not.
    empty_left = sim_pair(None, 64)["left"]
    assert empty_left is not None
    boards = np.flatnonzero((empty_left.target_status == 5) & (empty_left.distance_mm < 1500))
    assert boards.size >= 3
    r = BestEstimator(Rig.paper(resolution=64)).estimate(frames, 0.0, bg)
    used = r.zones["left"].used
    assert used.sum() > 0 and not np.any(mask & used)
    seen_board = boards[np.abs(left.distance_mm[boards] - empty_left.distance_mm[boards]) < 5]
    assert seen_board.size >= 1 and mask[seen_board].all()
    assert all(r.zones["left"].reasons[k] == "background" for k in seen_board)


def test_online_learning_from_the_empty_stretch_then_tracking() -> None:
    # Like the paper scenario: 5 s of empty frame (75 pairs), then the target appears.
    pipe = Pipeline(Rig.paper(resolution=16))
    for k in range(75):
        r = pipe.process(sim_pair(None, 16, k / 15.0, noise=True, seed=k), k / 15.0)
        assert not r.valid
    assert pipe.background.is_learned("left") and pipe.background.is_learned("right")
    results = [pipe.process(sim_pair((330.0, 660.0), 16, t, noise=True, seed=500 + i), t)
               for i, t in enumerate(np.arange(75, 105) / 15.0)]
    last = results[-1]
    assert last.valid and np.hypot(last.x_mm - 330.0, last.y_mm - 660.0) < 15.0


def test_a_target_there_from_the_first_frame_is_not_learned_away() -> None:
    # A still target in view when the service starts: the zones that explain the track
    # learn nothing, so after 4 s (three times what the background needs to be learned)
    # it is still tracked where it stands.
    from drivers.sim.scene import Scene

    scene = Scene.paper_rig((470.0, 500.0), physics="ideal", seed=3)
    pipe = Pipeline(Rig.paper(resolution=64))
    results = [pipe.process({s: scene.measure(s, 64, k / 15.0) for s in ("left", "right")},
                            k / 15.0) for k in range(60)]
    last = results[-10:]
    assert all(r.valid for r in last)
    assert max(np.hypot(r.x_mm - 470.0, r.y_mm - 500.0) for r in last) < 15.0


def test_a_floor_band_seen_through_an_unknown_roll_is_learned_away() -> None:
    # Both sensors rolled 135 deg in their brackets, the header says level: in the empty
    # frame the floor shows as a diagonal band of returns 0.8-1.3 m away that the first
    # fits call a target (measured: 63 of 75 empty frames with a position while such fits
    # froze their zones). A fit that rejects more zones than it keeps protects nothing,
    # so the band becomes background within a few seconds: no position in the last 2 s.
    from drivers.sim.scene import Scene, SensorError

    errors = {s: SensorError(roll_deg=135.0) for s in ("left", "right")}
    scene = Scene.paper_rig(None, physics="ideal", seed=5, sensor_errors=errors)
    pipe = Pipeline(Rig.paper(resolution=64))
    results = [pipe.process({s: scene.measure(s, 64, k / 15.0) for s in ("left", "right")},
                            k / 15.0) for k in range(75)]
    assert not any(r.valid for r in results[-30:])


def test_background_round_trips_through_plain_json() -> None:
    bg = captured_background(16)
    text = json.dumps(bg.to_dict())
    back = BackgroundModel.from_dict(json.loads(text))
    for sid in ("left", "right"):
        a, b = bg.distances(sid), back.distances(sid)
        assert a is not None and b is not None
        np.testing.assert_allclose(np.nan_to_num(a, posinf=-1), np.nan_to_num(b, posinf=-1),
                                   atol=0.01)
    frames = sim_pair(None, 16)
    assert np.array_equal(bg.background_mask(frames["left"]),  # type: ignore[arg-type]
                          back.background_mask(frames["left"]))  # type: ignore[arg-type]


def test_bad_background_dict_names_the_problem() -> None:
    import pytest

    with pytest.raises(ValueError, match="version"):
        BackgroundModel.from_dict({"version": 99})
    with pytest.raises(ValueError, match="16 or 64"):
        BackgroundModel.from_dict({"version": 1, "sensors": {"left": {"distance_mm": [1, 2]}}})


def test_near_limit_is_the_background_mask_as_one_comparison() -> None:
    # The estimator compares each distance with near_limit_mm instead of calling
    # background_mask per frame; both must agree zone for zone, and the cached limit must
    # follow the model as it learns online.
    bg = captured_background(64)
    frames = sim_pair((450.0, 450.0), 64, noise=True, seed=3)
    for sid, frame in frames.items():
        assert frame is not None
        limit = bg.near_limit_mm(sid, 64)
        assert limit is not None
        assert np.array_equal(frame.distance_mm >= limit, bg.background_mask(frame))
    online = BackgroundModel()
    empty = sim_pair(None, 64)["left"]
    assert empty is not None
    assert online.near_limit_mm("left", 64) is None  # nothing learned yet
    for _ in range(online.min_observations):
        online.observe(empty)
    limit = online.near_limit_mm("left", 64)
    assert limit is not None and np.array_equal(empty.distance_mm >= limit,
                                                online.background_mask(empty))
