"""``tof-tracker simulate`` and ``record --sim``: files a user can replay and evaluate."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter

import numpy as np
import pytest

from app.cli import main
from drivers.recording import Truth, open_recording
from tracking.frames import ZoneFrame


@pytest.mark.parametrize("scenario", ["paper-dark", "paper-room"])
@pytest.mark.parametrize("resolution", ["16", "64"])
def test_simulate_writes_the_paper_scenarios(tmp_path, capsys, scenario, resolution):
    out = tmp_path / "paper.jsonl.gz"
    # 6 s at 15 Hz: ticks t = 0, 1/15, ... 89/15 -> 90 ticks x 2 sensors = 180 frames; the
    # truth is "no target" from 0 s and P1 from 5 s (tick 75).
    code = main(["simulate", str(out), "--scenario", scenario, "--seconds", "6",
                 "--resolution", resolution, "--seed", "3"])
    assert code == 0
    assert "180 frames" in capsys.readouterr().out
    rec = open_recording(out)
    assert rec.header.resolution == int(resolution)
    assert rec.header.ranging_hz == 15.0
    assert rec.header.meta["lighting"] == scenario.removeprefix("paper-")
    items = list(rec)
    frames = [i for i in items if isinstance(i, ZoneFrame)]
    truths = [i for i in items if isinstance(i, Truth)]
    assert Counter(f.sensor_id for f in frames) == {"left": 90, "right": 90}
    assert all(f.resolution == int(resolution) for f in frames)
    assert truths == [Truth(0.0, None), Truth(5.0, "P1", 330.0, 330.0)]


def test_simulate_is_reproducible_by_seed(tmp_path):
    a, b, c = (tmp_path / n for n in ("a.jsonl", "b.jsonl", "c.jsonl"))
    for path, seed in ((a, "1"), (b, "1"), (c, "2")):
        assert main(["simulate", str(path), "--scenario", "walk", "--seconds", "2",
                     "--seed", seed, "--hz", "30"]) == 0
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


@pytest.mark.parametrize(("argv", "message"), [
    (["--scenario", "paper-dark", "--resolution", "64", "--hz", "60"],
     "--hz 60: at resolution 64 (8x8) the chip allows 1-15 Hz"),
    (["--scenario", "nope"], "--scenario nope: must be one of paper-dark, paper-room, walk"),
    (["--scenario", "walk", "--seconds", "0"], "--seconds 0: must be more than 0"),
    (["--scenario", "walk", "--resolution", "32"], "--resolution 32: must be 16 (4x4) or 64"),
    (["--scenario", "walk", "--lighting", "dusk"], "--lighting dusk: must be one of dark, "
     "room, sunlight"),
])
def test_simulate_refuses_bad_arguments_in_one_line(tmp_path, capsys, argv, message):
    assert main(["simulate", str(tmp_path / "x.jsonl"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert not (tmp_path / "x.jsonl").exists()


def test_simulate_will_not_overwrite_without_force(tmp_path, capsys):
    out = tmp_path / "x.jsonl"
    out.write_text("precious")
    assert main(["simulate", str(out), "--scenario", "empty", "--seconds", "1"]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert out.read_text() == "precious"
    assert main(["simulate", str(out), "--scenario", "empty", "--seconds", "1",
                 "--force"]) == 0
    assert open_recording(out).header.meta["scenario"] == "empty"


def test_simulate_refuses_a_wrong_suffix_as_a_process(tmp_path):
    out = subprocess.run([sys.executable, "-m", "app", "simulate", str(tmp_path / "x.csv"),
                          "--scenario", "walk"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.strip().endswith("the file name must end in .jsonl or .jsonl.gz")
    assert "Traceback" not in out.stderr


def test_record_sim_goes_through_the_emulated_chips_and_writes_truth(tmp_path, capsys):
    out = tmp_path / "rec.jsonl"
    # Real time: 0.6 s at 30 Hz is ~18 frames per sensor (the first may be lost to start-up).
    code = main(["record", str(out), "--seconds", "0.6", "--sim", "static", "--physics", "ideal",
                 "--ranging-hz", "30", "--config", str(_empty_config(tmp_path))])
    assert code == 0, capsys.readouterr().err
    rec = open_recording(out)
    assert rec.header.meta["scenario"] == "static"
    items = list(rec)
    frames = [i for i in items if isinstance(i, ZoneFrame)]
    counts = Counter(f.sensor_id for f in frames)
    assert set(counts) == {"left", "right"} and min(counts.values()) >= 8
    assert isinstance(items[0], Truth) and items[0].label == "C"
    assert all(0.0 <= f.t_s < 0.6 for f in frames)
    # The target at (500, 500) is on left's axis: its centre zones see it at ~657 mm. Real
    # time stamps seed the noise, so judge the per-zone median over the frames (a single
    # frame may carry one of the model's rare outliers or dropped zones).
    left = np.array([f.distance_mm[[5, 6, 9, 10]] for f in frames if f.sensor_id == "left"])
    assert np.all((np.median(left, axis=0) > 640.0) & (np.median(left, axis=0) < 680.0))


def _empty_config(tmp_path):
    path = tmp_path / "empty.toml"
    path.write_text("")
    return path


def test_record_names_a_missing_firmware_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "rec.jsonl"
    code = main(["record", str(out), "--seconds", "1", "--sim", "static",
                 "--firmware", str(tmp_path / "nowhere"),
                 "--config", str(_empty_config(tmp_path))])
    assert code == 2
    err = capsys.readouterr().err
    assert "firmware path" in err and "nowhere" in err and "does not exist" in err
    assert not out.exists()


def test_record_refuses_sim_options_without_sim(tmp_path, capsys):
    assert main(["record", str(tmp_path / "r.jsonl"), "--seconds", "1", "--lighting",
                 "room"]) == 2
    assert "--lighting, --seed and --imperfect (or --rig" in capsys.readouterr().err


def test_simulate_imperfect_keeps_the_nominal_rig_and_records_the_truth(tmp_path):
    perfect, imperfect = tmp_path / "p.jsonl", tmp_path / "i.jsonl"
    for path, extra in ((perfect, []), (imperfect, ["--imperfect"])):
        assert main(["simulate", str(path), "--scenario", "static", "--seconds", "1",
                     *extra]) == 0
    a, b = open_recording(perfect), open_recording(imperfect)
    assert a.header.sensors == b.header.sensors  # the header is the nominal rig
    truth = b.header.meta["sensor_errors_truth"]
    assert set(truth) == {"left", "right"} and truth["left"]["yaw_deg"] != 0.0
    assert "sensor_errors_truth" not in a.header.meta
    fa = next(a.frames())
    fb = next(b.frames())
    assert not (fa.distance_mm == fb.distance_mm).all()
