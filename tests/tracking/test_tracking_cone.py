"""The continuous cone model (tracking.cone) against a finely sampled cone, in any pose."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tracking.cone import ConeModel, cone_integrate, subset
from tracking.geometry import Rig, SensorPose
from tracking.layout import UPRIGHT, ZoneLayout
from tracking.model import ZoneModel, zone_returns


def _against_sampled(poses: list[SensorPose], resolution: int, layout: ZoneLayout,
                     count: int, seed: int
                     ) -> tuple[np.ndarray, tuple[np.ndarray, ...], np.ndarray, np.ndarray]:
    """Random candidates, the cone model's outputs for every zone of ``poses``, and the
    distance and signal of a cone sampled with 64 x 64 sub-rays per zone (its definition)."""
    cone = ConeModel.build(poses, resolution, 50.0, [layout] * len(poses))
    fine = ZoneModel.concat([ZoneModel.build(p, resolution, 64, layout=layout,
                                             columns=False) for p in poses])
    rng = np.random.default_rng(seed)
    cand = np.column_stack([rng.uniform(150, 800, count), rng.uniform(150, 850, count),
                            np.ones(count)])
    n = len(poses) * resolution
    zones = subset(cone, np.arange(n, dtype=np.intp), n, axial=True)
    out = cone_integrate(zones, cand @ zones.rows, n, 50.0)
    ref, signal, _miss, _depth = zone_returns(fine, cand[:, :2], 50.0, "axial")
    return cand, out, ref, signal


@pytest.mark.parametrize(("resolution", "pitch", "roll", "p90_mm", "max_mm"), [
    (16, 0.0, 0.0, 0.15, 0.3),    # level: one piece a zone (halves at 4x4)
    (64, 0.0, 0.0, 0.15, 0.3),
    (64, 0.0, 45.0, 0.3, 1.5),    # a diamond: two pieces with a triangular shadow
    (64, 0.0, 135.0, 0.3, 1.5),   # the paper's brackets in the fitted simulator
    (16, 0.0, 135.0, 0.3, 1.0),
    (64, 4.0, 0.0, 0.3, 1.0),     # pitched: a trapezoid in bearing
    (64, 2.0, -43.0, 0.3, 1.0),
])
def test_cone_model_is_the_limit_of_the_sampled_cone(resolution: int, pitch: float,
                                                     roll: float, p90_mm: float,
                                                     max_mm: float) -> None:
    # zone_returns with every one of 64 x 64 sub-rays per zone is the cone's definition
    # (a rolled or pitched zone's sub-rays all have their own bearing, so it is a fine
    # reference there; a level zone's 64 bearing columns leave a few hundredths of ripple).
    # Measured with 6 Gauss nodes a piece: p90 0.05-0.17 mm, worst 0.08-1.0 mm; 4 nodes
    # gave 0.39 mm p90 level at 4x4 and would fail here.
    rig = Rig.paper(resolution=resolution)
    poses = [replace(p, pitch_deg=pitch, roll_deg=roll) for p in rig.sensors]
    cand, (pred, found, gap, range_mm), ref, signal = _against_sampled(
        poses, resolution, UPRIGHT, 40, 7)
    hit = ~np.isnan(ref)
    both = found & hit
    strong = both & (signal > np.percentile(signal[both], 20))
    err = np.abs(pred - ref)[strong]
    assert strong.sum() > 300
    assert np.percentile(err, 90) < p90_mm and err.max() < max_mm
    # Where the sampled cone sees the target with any real weight, so does this model,
    # and a zone it predicts for is one whose bearings the cylinder reaches (gap < 1).
    assert not np.any(hit & ~found & (signal > 0.01 * np.median(signal[hit])))
    assert not np.any(found & (gap >= 1.0))
    # Range to the axis: left sensor at the origin.
    assert np.allclose(range_mm[:, 0], np.hypot(cand[:, 0], cand[:, 1]))


def test_cone_model_is_continuous_in_the_candidate() -> None:
    # Moving the target 0.1 mm at a time across a rolled sensor's zones: the prediction
    # changes by less than 0.1 mm a step (the fit's Jacobian needs a smooth model).
    rig = Rig.paper(resolution=64)
    poses = [replace(p, roll_deg=135.0) for p in rig.sensors[:1]]
    cone = ConeModel.build(poses, 64, 50.0)
    xs = np.arange(300.0, 340.0, 0.1)
    cand = np.column_stack([xs, np.full_like(xs, 500.0), np.ones_like(xs)])
    zones = subset(cone, np.arange(64, dtype=np.intp), 64, axial=True)
    pred, found, _gap, _rng = cone_integrate(zones, cand @ zones.rows, 64, 50.0)
    seen = found.all(axis=0)
    assert seen.sum() >= 2
    assert np.abs(np.diff(pred[:, seen], axis=0)).max() < 0.1


@pytest.mark.parametrize(("resolution", "roll", "orientation", "fov_scale"), [
    (64, 0.0, "upside_down", 1.0),
    (64, 135.0, "mirrored", 1.0),   # a rolled, mirrored grid: pieces of the upright one
    (16, 135.0, "upside_down", 1.0),
    (16, 0.0, "flipped", 1.04),     # with a wider field of view
])
def test_reversed_grids_predict_what_their_own_sampled_cone_does(
        resolution: int, roll: float, orientation: str, fov_scale: float) -> None:
    # A turned-over or mirrored grid's pieces are the upright grid's reordered
    # (tracking.cone.zone_pieces): every zone must still predict what the finely sampled
    # cone of that layout gives, zone by zone (a wrong reordering is off by the range
    # difference between two zones: tens of millimetres).
    layout = ZoneLayout.named(orientation, fov_scale)
    rig = Rig.paper(resolution=resolution)
    poses = [replace(p, roll_deg=roll) for p in rig.sensors]
    _cand, (pred, found, _gap, _rng), ref, signal = _against_sampled(
        poses, resolution, layout, 30, 11)
    both = found & ~np.isnan(ref)
    strong = both & (signal > np.percentile(signal[both], 20))
    err = np.abs(pred - ref)[strong]
    assert strong.sum() > 150
    assert np.percentile(err, 90) < 0.3 and err.max() < 1.5


def test_a_zone_set_from_its_cached_target_zones_is_the_same_model() -> None:
    # best caches the pieces of the zones that saw the target and adds the empty zones of
    # each fit (tracking.cone.subset's ``used``): the same prediction, bit for bit.
    rig = Rig.paper(resolution=64)
    poses = [replace(p, roll_deg=135.0) for p in rig.sensors]
    cone = ConeModel.build(poses, 64, 50.0)
    zones = np.array([20, 21, 28, 29, 36, 90, 91, 99, 12, 13, 44, 100], dtype=np.intp)
    n = 8
    direct = subset(cone, zones, n, axial=True)
    reused = subset(cone, zones, n, axial=True, used=subset(cone, zones[:n], n, axial=True))
    cand = np.array([[480.0, 520.0, 1.0], [481.0, 520.0, 1.0], [480.0, 521.0, 1.0]])
    a = cone_integrate(direct, cand @ direct.rows, n, 50.0)
    b = cone_integrate(reused, cand @ reused.rows, n, 50.0)
    assert a[1].any()
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
