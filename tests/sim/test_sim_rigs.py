"""The randomised rig: seeded, within its documented ranges, and never told to the tracking."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest

from app.cli import main
from app.commands.evaluate import run_recording
from drivers.recording import open_recording
from drivers.sim.physics import FITTED, SIM_DISTANCE_MODELS
from drivers.sim.rigs import ORIENTATION_FLIP_P, deviations_for, random_deviations
from drivers.sim.scenarios import make_scenario
from drivers.sim.scene import frame_interior_mm
from tracking.pipeline import ESTIMATORS


def test_random_rig_is_seeded():
    a, b, c = (random_deviations(s, FITTED) for s in (4, 4, 5))
    assert a == b and a != c
    assert a.to_meta() == b.to_meta()


def test_random_rigs_stay_within_their_documented_ranges():
    rigs = [random_deviations(seed, FITTED) for seed in range(400)]
    errors = [e for rig in rigs for e in rig.sensor_errors.values()]
    flipped = np.mean([abs(e.roll_deg) > 90 for e in errors])
    mirrored = np.mean([e.mirrored for e in errors])
    # 800 sensors, p = 0.1 each: 95 % of such samples lie within 0.1 +- 0.021.
    assert abs(flipped - ORIENTATION_FLIP_P) < 0.03 and abs(mirrored - ORIENTATION_FLIP_P) < 0.03
    assert all(-20.0 <= e.range_offset_mm <= 20.0 for e in errors)
    assert all(abs(e.fov_deg - FITTED.fov_deg) <= 3.0 for e in errors if e.fov_deg)
    assert all(0.0 <= e.zone_bias_mm <= 6.0 and 1.0 <= e.noise_scale <= 2.0 for e in errors)
    assert all(0.0 <= r.physics.target_excess_mm <= 70.0 for r in rigs)
    assert all(0.8 <= r.radius_scale <= 1.25 and 350 <= r.mount_height_mm <= 700 for r in rigs)
    conventions = [r.physics.distance_model for r in rigs]
    assert set(conventions) == set(SIM_DISTANCE_MODELS)
    assert 0.42 < np.mean([c == FITTED.distance_model for c in conventions]) < 0.58
    assert 0.42 < np.mean([r.extras == ("outside",) for r in rigs]) < 0.58
    assert all("second-person" not in r.extras for r in rigs)


def test_the_header_keeps_the_nominal_rig():
    nominal = make_scenario("paper-dark", seed=3)
    for kind in ("imperfect", "random"):
        deviated = make_scenario("paper-dark", seed=3, rig=kind, rig_seed=9)
        assert deviated.nominal_rig() == nominal.nominal_rig()
        assert deviated.meta["sim_truth"]["rig"] == kind
        assert deviated.meta["distance_model"] == "axial"
    rig = make_scenario("paper-dark", rig="random", rig_seed=9).scene
    # ... while the world behind it differs: poses, radius and frames.
    assert rig.true_pose("left") != rig.rig.sensor("left")
    assert rig.targets[0].radius_mm != nominal.scene.targets[0].radius_mm
    assert not np.array_equal(rig.measure("left", 16, 6.0).distance_mm,
                              nominal.scene.measure("left", 16, 6.0).distance_mm)


def test_extras_add_people_the_truth_does_not_follow():
    scen = make_scenario("paper-dark", seed=2, extras=("outside", "second-person"))
    assert len(scen.scene.targets) == 3
    assert scen.scene.truth(7.0) == ("P1", 330.0, 330.0)
    outside, second = scen.scene.targets[1:]
    _, _, _, y1 = frame_interior_mm()
    ys = [p[2] for t in np.arange(0.0, 45.0, 0.5) if (p := outside.trajectory.at(float(t)))]
    assert ys and min(ys) >= y1 + 250.0
    assert outside.shape == second.shape == "person"
    inside = [p for t in np.arange(0.0, 45.0, 0.25) if (p := second.trajectory.at(float(t)))]
    assert all(p[0] is None for p in inside)  # unlabelled, so never scored
    with pytest.raises(ValueError, match="unknown extras"):
        make_scenario("walk", extras=("ghost",))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown rig 'wonky'; choose one of nominal"):
        deviations_for("wonky")


def test_no_estimator_reads_what_the_simulator_did(tmp_path):
    # The same recording twice: once with the simulator's truth in the header's meta, once
    # with that truth replaced by a lie. Every estimator must give the same estimates.
    honest = tmp_path / "honest.jsonl.gz"
    assert main(["simulate", str(honest), "--scenario", "paper-dark", "--seconds", "7",
                 "--rig", "random", "--rig-seed", "11", "--seed", "1"]) == 0
    with gzip.open(honest, "rt", encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    header = json.loads(lines[0])
    assert header["meta"]["sim_truth"]["rig"] == "random"
    lie = random_deviations(99, FITTED).to_meta()
    header["meta"]["sim_truth"] = lie
    header["meta"]["sensor_errors_truth"] = lie["sensor_errors"]
    tampered = tmp_path / "tampered.jsonl"
    tampered.write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n", encoding="utf-8")
    for estimator in ESTIMATORS:
        a = run_recording(honest, estimator, None).estimates
        b = run_recording(tampered, estimator, None).estimates
        assert a and a == b


def test_simulate_rig_options_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "r.jsonl"
    assert main(["simulate", str(out), "--scenario", "walk-legs", "--seconds", "1",
                 "--rig", "random", "--rig-seed", "5", "--extra", "outside",
                 "--physics", "ideal"]) == 0
    assert "rig random, physics random-5" in capsys.readouterr().out
    meta = open_recording(out).header.meta
    assert meta["sim_truth"]["rig_seed"] == 5 and meta["sim_truth"]["extras"] == ["outside"]
    for argv, message in ((["--rig", "crooked"], "--rig crooked: must be one of nominal"),
                          (["--physics", "real"], "--physics real: must be one of fitted"),
                          (["--extra", "dog"], "--extra dog: must be one of outside"),
                          (["--rig", "random", "--imperfect"], "--imperfect and --rig random")):
        assert main(["simulate", str(tmp_path / "x.jsonl"), "--scenario", "walk",
                     *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err


def test_the_papers_rig_hides_its_bracket_roll_and_errors_from_the_header():
    paper = make_scenario("paper-dark")
    assert [p.roll_deg for p in paper.nominal_rig().sensors] == [0.0, 0.0]
    assert [p.yaw_deg for p in paper.nominal_rig().sensors] == [45.0, 135.0]
    assert [paper.scene.true_pose(s).roll_deg for s in ("left", "right")] == [135.0, 135.0]
    hidden = paper.meta["sim_truth"]["sensor_errors"]
    assert hidden["left"]["yaw_deg"] == -2.0 and hidden["right"]["range_offset_mm"] == 15.3
    assert hidden["left"]["roll_deg"] == 135.0 and hidden["right"]["roll_deg"] == 135.0
    upside = make_scenario("paper-dark", rig="random", rig_seed=3)  # brackets on any rig
    drawn = upside.meta["sim_truth"]["sensor_errors"]
    assert all(abs(e["roll_deg"]) > 90.0 for e in drawn.values())
    ideal = make_scenario("paper-dark", rig="ideal", physics="ideal")
    assert [p.roll_deg for p in ideal.nominal_rig().sensors] == [0.0, 0.0]
    assert ideal.scene.sensor_errors == {} and ideal.scene.physics.name == "ideal"
    walk = make_scenario("walk")  # other scenarios: the header's rig exactly
    assert walk.scene.sensor_errors == {}
    assert [p.roll_deg for p in walk.nominal_rig().sensors] == [0.0, 0.0]
