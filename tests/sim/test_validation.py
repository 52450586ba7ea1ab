"""The fit to the paper's tables: its bookkeeping, its shortcut, and the defaults it chose."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.validation.runs import SPOTS_MM, Continuous, World, program_positions, render
from app.validation.tables import paper_spots
from drivers.sim.scene import Scene, SensorError
from tracking.geometry import Rig
from tracking.paper_program import PaperProgram

TABLES = Path(__file__).resolve().parents[1] / "data" / "paper_tables.csv"


def test_the_tables_give_the_papers_own_table_3_and_the_label_swap():
    # Table 3 of the paper, exp2: P1 8.89 / 14.77, P4 18.66 / 13.28 (population std).
    dark = paper_spots(TABLES, "exp2")
    assert dark[(330.0, 330.0)][1].std == pytest.approx((8.89, 14.77), abs=0.01)
    assert dark[(330.0, 660.0)][1].std == pytest.approx((18.66, 13.28), abs=0.01)
    # exp1 prints P3 at (330, 660), but its estimates sit near (651, 718): swapped.
    swapped = paper_spots(TABLES, "exp1")
    printed = paper_spots(TABLES, "exp1", swap_exp1=False)
    assert swapped[(660.0, 660.0)][0] == "P3" and printed[(330.0, 660.0)][0] == "P3"
    assert swapped[(660.0, 660.0)][1].mean == pytest.approx((650.7, 717.6), abs=0.1)


def test_the_program_divides_by_zero_on_an_upright_rig():
    # Upright, sensor one's zone 3 (top left, looking 15-30 deg up) sees nothing in the
    # room; the program's A = min(...) is 0 and it would have crashed. Rolled 135 deg (the
    # fitted brackets) the four zones look level and see the target (in the ideal physics
    # its near surface, read along the axis: ~100 mm short of the axis in y).
    program = PaperProgram(Rig.paper())
    upright = Scene.paper_rig((330.0, 330.0), noise=False, physics="ideal")
    frames = {s: upright.measure(s, 16, 0.0) for s in ("left", "right")}
    assert program.estimate(frames, 0.0).flags == ("division_by_zero",)
    rolled = Scene.paper_rig((330.0, 330.0), noise=False, physics="ideal",
                             rolls_deg=(135.0, 135.0))
    result = program.estimate({s: rolled.measure(s, 16, 0.0) for s in ("left", "right")}, 0.0)
    assert result.valid and np.hypot(result.x_mm - 330.0, result.y_mm - 330.0) < 120.0


def test_re_evaluating_renderings_matches_rendering_again():
    # The fit applies excess, offsets, bias and noise scale to stored renderings instead of
    # rendering again (app/validation/runs.py). Rendered directly with those values, the
    # program's positions agree to the millimetre in nearly every frame.
    world = World(convention="radial", rolls_deg=(135.0, 135.0), yaws_deg=(-2.0, 2.0))
    p = Continuous(excess_mm=20.0, sigma_bias=3.0, noise_scale=1.4, offsets_mm=(-10.0, 12.0))
    runs = [render(world, i, (5,), 6) for i in (0, 1)]
    shortcut = program_positions(runs[0], runs[1], p, exact=True)
    physics = world.physics(target_excess_mm=20.0, sigma_bias=3.0, noise_scale=1.4)
    errors = {sid: replace(world.sensor_error(i), range_offset_mm=p.offsets_mm[i])
              for i, sid in enumerate(("left", "right"))}
    direct = []
    from app.validation.runs import spot_schedule
    from drivers.sim.targets import SimTarget

    schedule, times = spot_schedule(6)
    scene = Scene.paper_rig(targets=[SimTarget(schedule)], seed=5, physics=physics,
                            sensor_errors=errors)
    program = PaperProgram(Rig.paper())
    for spot_times in times:
        row = []
        for t in spot_times:
            r = program.estimate({s: scene.measure(s, 16, t) for s in ("left", "right")}, t)
            row.append((r.x_mm, r.y_mm) if r.valid else (np.nan, np.nan))
        direct.append(row)
    diff = np.abs(np.asarray(direct, dtype=float) - shortcut)
    assert diff.shape == (len(SPOTS_MM), 6, 2)
    assert np.nanmean(diff <= 2.0) >= 0.95


def test_the_fitted_defaults_reproduce_table_2(capsys):
    # The smoke version of `tof-tracker validate`: the simulator's defaults, two seeds,
    # paper-program in the pipeline. Table 2's per-spot means within 15 mm, its Table 3
    # average std within a factor of 1.5.
    assert main(["validate", "--check", "--quick", "--json", "--tables", str(TABLES)]) == 0
    check = json.loads(capsys.readouterr().out)["check"]
    dark = check["comparisons"]["exp2"]
    assert [round(s["mean_error_mm"]) <= 15 for s in dark["spots"]] == [True] * 4
    assert 1 / 1.5 <= dark["std_avg_ratio"] <= 1.5
    assert all(s["valid"] >= 0.95 for s in dark["spots"])
    # Room light: what the docs call unmatched stays visible (P4 far off, > 50 mm).
    room = check["comparisons"]["exp1"]
    assert room["worst_mean_mm"] > 50.0


def test_validate_refuses_missing_tables_in_one_line(tmp_path, capsys):
    assert main(["validate", "--check", "--tables", str(tmp_path / "none.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert "the paper's tables are not there; pass --tables CSV" in err and "\n" not in err


def test_sensor_error_for_the_fit_keeps_orientation_and_yaw():
    world = World(rolls_deg=(135.0, 90.0), mirrored=(False, True), yaws_deg=(-2.0, 3.0))
    assert world.sensor_error(1) == SensorError(roll_deg=90.0, yaw_deg=3.0, mirrored=True)
