"""Pipeline: estimator switching, missing sensors, calibration applied to frames."""

from __future__ import annotations

import numpy as np
import pytest

from tests.tracking.conftest import captured_background, sim_pair
from tracking.calibration import Calibration, SensorCorrection
from tracking.geometry import Rig
from tracking.pipeline import Pipeline


def test_paper_pipeline_is_raw_and_best_is_tracked() -> None:
    rig = Rig.paper(resolution=16)
    pipe = Pipeline(rig, estimator="paper")
    r = pipe.process(sim_pair((500.0, 500.0), 16), 0.0)
    assert r.estimator == "paper" and r.valid and r.vx_mm_s is None
    pipe.set_estimator("best")
    pipe.capture_background([sim_pair(None, 16)])
    assert not pipe.learn_online
    out = [pipe.process(sim_pair((500.0, 500.0), 16, k / 15.0), k / 15.0) for k in range(4)]
    # Birth after 3 consistent hits: the first two are "no target" (tentative).
    assert [o.valid for o in out] == [False, False, True, True]
    assert "tentative" in out[0].flags
    assert np.hypot(out[-1].x_mm - 500.0, out[-1].y_mm - 500.0) < 2.0
    assert out[-1].vx_mm_s is not None and abs(out[-1].vx_mm_s) < 50.0
    with pytest.raises(ValueError, match="paper, paper-program, best"):
        pipe.set_estimator("magic")


def test_a_missing_sensor_degrades_but_keeps_tracking() -> None:
    rig = Rig.paper(resolution=64)
    pipe = Pipeline(rig, background=captured_background(64))
    for k in range(3):
        pipe.process(sim_pair((450.0, 500.0), 64, k / 15.0), k / 15.0)
    frames = sim_pair((450.0, 500.0), 64, 0.2)
    frames["right"] = None
    r = pipe.process(frames, 0.2)
    assert r.valid and r.degraded and "single_sensor" in r.flags
    assert r.zones["right"].reasons[0] == "missing"
    assert np.hypot(r.x_mm - 450.0, r.y_mm - 500.0) < 15.0


def test_calibration_offset_is_applied_to_the_frames() -> None:
    # Frames of "left" read 30 mm long; a calibration with offset -30 mm undoes it.
    rig = Rig.paper(resolution=64)
    cal = Calibration({"left": SensorCorrection(offset_mm=-30.0)})
    pipe = Pipeline(rig, calibration=cal)
    frames = sim_pair((450.0, 500.0), 64)
    left = frames["left"]
    assert left is not None
    corrected = cal.correct_frame(left)
    has = left.nb_target_detected > 0
    np.testing.assert_allclose(corrected.distance_mm[has], left.distance_mm[has] - 30.0)
    assert pipe.rig.sensor("left") == rig.sensor("left")
