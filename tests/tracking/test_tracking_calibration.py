"""Calibration recovers a deliberately wrong range offset and yaw."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.tracking.conftest import sim_pair
from tracking.background import BackgroundModel
from tracking.calibration import Calibration, SensorCorrection, fit_calibration, samples_from_frames
from tracking.frames import ZoneFrame
from tracking.geometry import Rig

SPOTS = [(300.0, 350.0), (650.0, 330.0), (600.0, 650.0), (350.0, 700.0), (480.0, 500.0),
         (420.0, 820.0)]


def test_calibration_recovers_offset_and_yaw() -> None:
    # Truth: the paper's rig. The frames of "left" read 25 mm long (a range offset) and the
    # header says "right" looks 3 deg further than it does (yaw 138 instead of 135). The fit
    # must find offset -25 mm for left and yaw -3 deg for right, and the residuals drop.
    true_rig = Rig.paper(resolution=64)
    wrong_rig = Rig(sensors=(true_rig.sensors[0], replace(true_rig.sensors[1], yaw_deg=138.0)),
                    resolution=64)
    def shifted(xy: tuple[float, float] | None) -> dict[str, ZoneFrame | None]:
        pair = sim_pair(xy, 64)
        left = pair["left"]
        assert left is not None
        has = left.nb_target_detected > 0
        pair["left"] = replace(left, distance_mm=np.where(has, left.distance_mm + 25.0, 0.0))
        return pair

    background = BackgroundModel()
    background.capture([shifted(None)])  # the empty frame keeps the boards out of the fit
    frames, truth = [], []
    for xy in SPOTS:
        for frame in shifted(xy).values():
            assert frame is not None
            frames.append(frame)
            truth.append(xy)
    samples = samples_from_frames(wrong_rig, frames, truth, background)
    assert {s.sensor_id for s in samples} == {"left", "right"}
    report = fit_calibration(wrong_rig, samples, fit_baseline=False, fit_radius=False)
    cal = report.calibration
    left_fix = cal.sensors["left"]
    # Offset and scale trade off over the spots' 400-900 mm, so check the correction they
    # make together: a left reading d must become d - 25 there.
    for d in (400.0, 650.0, 900.0):
        assert left_fix.scale * d + left_fix.offset_mm == pytest.approx(d - 25.0, abs=2.5)
    right_fix = cal.sensors["right"]
    assert right_fix.scale * 650.0 + right_fix.offset_mm == pytest.approx(650.0, abs=2.5)
    assert cal.sensors["right"].yaw_deg == pytest.approx(-3.0, abs=0.3)
    assert cal.sensors["left"].yaw_deg == pytest.approx(0.0, abs=0.3)
    assert report.rms_after_mm < report.rms_before_mm / 3
    assert report.best_model == "axial"
    corrected = cal.apply(wrong_rig)
    assert corrected.sensor("right").yaw_deg == pytest.approx(135.0, abs=0.3)


def test_calibration_round_trips_and_rejects_nonsense() -> None:
    cal = Calibration({"left": SensorCorrection(-3.5, 1.01, 0.25)}, 941.0, 48.0, "radial")
    back = Calibration.from_dict(cal.to_dict())
    assert back == cal
    with pytest.raises(ValueError, match="scale"):
        Calibration.from_dict({"sensors": {"left": {"scale": 5}}})
    with pytest.raises(ValueError, match="distance_model"):
        Calibration.from_dict({"distance_model": "diagonal"})
    with pytest.raises(ValueError, match="baseline_mm"):
        Calibration.from_dict({"baseline_mm": -1})


def test_calibration_needs_two_spots_per_sensor() -> None:
    rig = Rig.paper(resolution=64)
    pair = sim_pair((500.0, 500.0), 64)
    frames = [f for f in pair.values() if f is not None]
    samples = samples_from_frames(rig, frames, [(500.0, 500.0)] * 2)
    with pytest.raises(ValueError, match="at least 2"):
        fit_calibration(rig, samples)


def test_orientation_search_finds_an_upside_down_sensor_at_known_spots() -> None:
    from drivers.sim.scene import Scene, SensorError
    from tracking.calibration import choose_orientations

    errors = {"right": SensorError(roll_deg=180.0)}
    empty = Scene.paper_rig(None, noise=False, sensor_errors=errors, physics="ideal")
    background = BackgroundModel()
    background.capture([{s: empty.measure(s, 64, 0.0) for s in ("left", "right")}])
    frames, truth = [], []
    for xy in SPOTS:
        scene = Scene.paper_rig(xy, noise=False, sensor_errors=errors, physics="ideal")
        for s in ("left", "right"):
            frames.append(scene.measure(s, 64, 0.0))
            truth.append(xy)
    rig = Rig.paper(resolution=64)
    choice = choose_orientations(rig, frames, truth, background)
    assert choice.orientations == {"left": "upright", "right": "upside_down"}
    assert choice.ratio["right"] > 5.0 and choice.ratio["left"] > 3.0
    # Fitted with that layout the residuals are small; read upright they are not.
    samples = samples_from_frames(rig, frames, truth, background, choice.orientations)
    good = fit_calibration(rig, samples, orientations=choice.orientations,
                           models=("axial",), fit_baseline=False, fit_radius=False)
    assert good.rms_after_mm < 5.0
    assert good.calibration.adjustment().of("right").layout.orientation == "upside_down"


def test_implausible_fits_are_named() -> None:
    from tracking.calibration import CalibrationReport, check_plausible

    rig = Rig.paper(resolution=64)
    cal = Calibration({"left": SensorCorrection(offset_mm=-5.0)}, baseline_mm=551.0,
                      target_radius_mm=235.0)
    report = CalibrationReport(cal, 30.0, 28.0, 100, {"axial": 28.0}, "axial", noise_mm=4.0)
    problems = check_plausible(report, rig, loso_mm=45.0)
    text = " | ".join(problems)
    assert "baseline 551 mm" in text and "41%" in text
    assert "radius 235 mm" in text
    assert "7.0 times the readings' noise" in text  # limit 5
    assert "45 mm off" in text
    fine = CalibrationReport(Calibration({"left": SensorCorrection(offset_mm=-5.0)}, 941.0,
                                         49.0), 8.0, 5.0, 100, {"axial": 5.0}, "axial",
                             noise_mm=4.0)
    assert check_plausible(fine, rig, loso_mm=6.0) == []


def test_calibration_file_carries_orientation_and_loso_error() -> None:
    cal = Calibration({"right": SensorCorrection(1.0, 1.0, 0.5, "upside_down")}, 941.0, 48.0,
                      "axial", loso_error_mm=6.5)
    back = Calibration.from_dict(cal.to_dict())
    assert back == cal
    with pytest.raises(ValueError, match="orientation"):
        Calibration.from_dict({"sensors": {"left": {"orientation": "sideways"}}})
