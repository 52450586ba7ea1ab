"""The sampled cone model (tracking.model): its constants and its ripple."""

from __future__ import annotations

import numpy as np

from tracking.cone import ConeModel, cone_integrate, subset
from tracking.geometry import Rig
from tracking.model import ZoneModel, zone_cos_centre, zone_returns


def test_continuous_cos_centre_is_the_limit_of_the_sampled_one() -> None:
    # The distance-convention factor of each zone, int cos^3 / int cos^2: the sampled
    # model's sum over 64 x 64 sub-rays and the cached continuous constant agree to 1e-5
    # (the factor itself runs from about 0.86 in the corners to 0.98-0.99 at the centre).
    for resolution in (16, 64):
        pose = Rig.paper(resolution=resolution).sensors[0]
        sampled = ZoneModel.build(pose, resolution, 64).cos_centre
        continuous = zone_cos_centre(resolution)
        assert np.abs(sampled - continuous).max() < 1e-5
        assert continuous.min() < 0.9 and 0.97 < continuous.max() < 1.0


def test_the_sampled_model_steps_where_the_continuous_one_is_smooth() -> None:
    # Moving the target 0.1 mm at a time across a zone edge: the sampled 6 x 6 model jumps
    # by more than a millimetre between some neighbouring steps (a sub-ray column entering
    # the silhouette), the continuous cone model changes by less than 0.1 mm per step.
    rig = Rig.paper(resolution=16)
    cone = ConeModel.build(rig.sensors[:1], 16, 50.0)
    coarse = ZoneModel.build(rig.sensors[0], 16, 6)
    xs = np.arange(300.0, 340.0, 0.1)
    cand = np.column_stack([xs, np.full_like(xs, 500.0), np.ones_like(xs)])
    zones = subset(cone, np.arange(16, dtype=np.intp), 16, axial=True)
    pred, found, _gap, _rng = cone_integrate(zones, cand @ zones.rows, 16, 50.0)
    pred = np.where(found, pred, np.nan)
    ref, *_ = zone_returns(coarse, cand[:, :2], 50.0)
    zone = int(np.argmax(np.sum(~np.isnan(pred) & ~np.isnan(ref), axis=0)))
    assert np.nanmax(np.abs(np.diff(pred[:, zone]))) < 0.1
    assert np.nanmax(np.abs(np.diff(ref[:, zone]))) > 1.0
