"""Estimator ``best`` against the simulator's noise-free frames (the truth)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.tracking.conftest import captured_background, grid, hand_frame, sim_pair
from tracking.background import BackgroundModel
from tracking.best import BestEstimator
from tracking.geometry import Rig
from tracking.result import ZONE_REASONS

# Interior of the 1 m frame seen by both sensors, 75 mm apart: 7 x 8 = 56 positions.
GRID = grid(range(250, 701, 75), range(250, 776, 75))


def _errors(resolution: int, background: BackgroundModel) -> np.ndarray:
    est = BestEstimator(Rig.paper(resolution=resolution))
    errs = []
    for x, y in GRID:
        r = est.estimate(sim_pair((x, y), resolution), 0.0, background)
        assert r.valid, f"no position for a target at ({x}, {y})"
        errs.append(np.hypot(r.x_mm - x, r.y_mm - y))
    return np.asarray(errs)


@pytest.mark.parametrize("resolution", [16, 64])
def test_best_noise_free_within_2mm_over_the_frame(
        resolution: int, backgrounds: dict[int, BackgroundModel]) -> None:
    # Every one of the 56 spots within 2 mm (issue 8). The data are the simulator's integer
    # millimetres, so a zone's distance carries up to 0.5 mm of rounding; the simulator
    # samples each zone with sub-rays 0.75 degrees apart (drivers/sim/scene.py), the estimator
    # integrates the cone continuously (tracking.cone): neither the rounding
    # nor the remaining sampling ripple of the simulator may move the fit by 2 mm.
    errs = _errors(resolution, backgrounds[resolution])
    assert errs.max() < 2.0, f"worst {errs.max():.2f} mm at {GRID[int(errs.argmax())]}"
    assert np.median(errs) < 1.0


def test_single_sensor_still_gives_a_degraded_position(
        backgrounds: dict[int, BackgroundModel]) -> None:
    # (500, 450) seen by "right" alone (the left frame is missing): range and bearing.
    est = BestEstimator(Rig.paper(resolution=64))
    frames = sim_pair((500.0, 450.0), 64)
    frames["left"] = None
    r = est.estimate(frames, 0.0, backgrounds[64])
    assert r.valid and r.degraded and "single_sensor" in r.flags
    assert np.hypot(r.x_mm - 500.0, r.y_mm - 450.0) < 15.0
    assert r.zones["left"].reasons == ("missing",) * 64
    assert r.quality <= 0.5


def test_every_zone_has_a_reason_and_residuals_are_small_where_used(
        backgrounds: dict[int, BackgroundModel]) -> None:
    est = BestEstimator(Rig.paper(resolution=64))
    r = est.estimate(sim_pair((450.0, 500.0), 64), 0.0, backgrounds[64])
    for sid, expl in r.zones.items():
        assert len(expl.reasons) == 64
        assert set(expl.reasons) <= set(ZONE_REASONS)
        used = expl.used
        assert used.sum() >= 2, sid
        assert expl.residual_mm is not None
        assert np.all(np.abs(expl.residual_mm[used]) < 2.0)  # integer mm rounding
        assert expl.counts().get("background", 0) > 0  # floor and boards recognised
    assert r.sigma_mm is not None and 0 < r.sigma_mm < 10
    assert r.covariance_mm2 is not None and r.covariance_mm2.shape == (2, 2)
    assert r.quality > 0.9


def test_outlier_zone_is_rejected_and_named(backgrounds: dict[int, BackgroundModel]) -> None:
    # Corrupt one target zone by -150 mm (a ghost return): the fit must not move and the
    # zone must be marked "outlier".
    est = BestEstimator(Rig.paper(resolution=64))
    frames = sim_pair((400.0, 500.0), 64)
    clean = est.estimate(frames, 0.0, backgrounds[64])
    k = int(np.flatnonzero(clean.zones["left"].used)[0])
    left = frames["left"]
    assert left is not None
    dist = left.distance_mm.copy()
    dist[k] -= 150.0
    frames["left"] = type(left)(left.sensor_id, left.t_s, left.seq, dist, left.target_status,
                                left.nb_target_detected, left.range_sigma_mm)
    r = est.estimate(frames, 0.0, backgrounds[64])
    assert r.zones["left"].reasons[k] == "outlier"
    assert np.hypot(r.x_mm - clean.x_mm, r.y_mm - clean.y_mm) < 1.0
    # The selection is cached per zone-status pattern (both frames share it): the next
    # clean frame must not inherit the outlier, and gives exactly the first clean result.
    again = est.estimate(sim_pair((400.0, 500.0), 64), 0.0, backgrounds[64])
    assert again.zones["left"].reasons == clean.zones["left"].reasons
    assert again.zones["left"].reasons[k] == "used"
    assert (again.x_mm, again.y_mm) == (clean.x_mm, clean.y_mm)


def test_ambient_light_lowers_quality_and_is_flagged() -> None:
    est = BestEstimator(Rig.paper(resolution=16))
    dark = est.estimate(sim_pair((450.0, 450.0), 16, noise=True, seed=2), 0.0,
                        captured_background(16, 5, noise=True))
    sun = est.estimate(sim_pair((450.0, 450.0), 16, noise=True, lighting="sunlight", seed=2),
                       0.0, captured_background(16, 5, noise=True, lighting="sunlight"))
    assert "ambient_degraded" not in dark.flags
    assert "ambient_degraded" in sun.flags
    assert sun.quality < dark.quality


def test_resolution_mismatch_is_a_clear_error() -> None:
    est = BestEstimator(Rig.paper(resolution=64))
    with pytest.raises(ValueError, match="configured for 64"):
        est.estimate({"left": hand_frame("left", {1: 500.0}), "right": None}, 0.0)


@pytest.mark.parametrize(("pitch", "roll"), [(3.0, 0.0), (0.0, 135.0), (2.0, -43.0)])
def test_pitched_or_rolled_rig_uses_the_continuous_model_and_tracks(pitch: float,
                                                                    roll: float) -> None:
    # A rig whose stated pose is pitched or rolled (the paper's brackets: 135 deg) uses the
    # same continuous cone model as a level one (tracking.cone), not the sampled one. The
    # simulator renders the same rig noise-free, so the fit must land within 2 mm.
    from dataclasses import replace

    from drivers.sim.scene import Scene

    scene = Scene.paper_rig((450.0, 500.0), noise=False, physics="ideal")
    posed = replace(scene.rig, sensors=tuple(replace(p, pitch_deg=pitch, roll_deg=roll)
                                             for p in scene.rig.sensors))
    scene = replace(scene, rig=posed, _cache={})
    empty = replace(scene, targets=[], _cache={})
    bg = BackgroundModel()
    bg.capture([{s: empty.measure(s, 64, 0.0) for s in ("left", "right")}])
    est = BestEstimator(replace(posed, resolution=64))
    assert est._cone is not None and est._sampled is None
    r = est.estimate({s: scene.measure(s, 64, 0.0) for s in ("left", "right")}, 0.0, bg)
    assert r.valid and np.hypot(r.x_mm - 450.0, r.y_mm - 500.0) < 2.0


def test_depth_split_column_medians_are_numpys() -> None:
    # The depth split (a person behind the target, seen in the next column) compares each
    # bearing column's median range; one sort gives what np.unique and np.median per column
    # give, ties, even counts and repeated readings included.
    from tracking.best import _column_medians

    rng = np.random.default_rng(3)
    for _ in range(300):
        n = int(rng.integers(1, 40))
        cols = np.round(rng.integers(-4, 5, n) + rng.choice([0.0, 0.375], n), 3)
        d = rng.uniform(200.0, 2500.0, n)
        d[rng.random(n) < 0.3] = 800.0  # repeated readings
        ucols, med = _column_medians(d, cols)
        assert np.array_equal(ucols, np.unique(cols))
        assert np.array_equal(med, [np.median(d[cols == c]) for c in ucols])
