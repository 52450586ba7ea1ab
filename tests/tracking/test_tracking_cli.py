"""``tof-tracker evaluate`` and ``calibrate`` end to end on simulated recordings."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main

# The paper's Tables 1 and 2 (a copy of ../shared/data/paper_tables.csv, kept with the tests).
TABLES = Path(__file__).resolve().parents[1] / "data" / "paper_tables.csv"


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """paper-dark at 5 Hz for 17 s: 5 s empty, P1 (330, 330) 10 s, P2 (660, 330) 2 s (the
    ideal physics and rig: these tests check the commands, not the estimator's realism)."""
    out = tmp_path_factory.mktemp("rec") / "paper.jsonl.gz"
    assert main(["simulate", str(out), "--scenario", "paper-dark", "--seconds", "17",
                 "--hz", "5", "--seed", "3", "--physics", "ideal", "--rig", "ideal"]) == 0
    return out


def test_evaluate_json_scores_best_far_better_than_paper(
        recording: Path, capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    assert main(["evaluate", str(recording), "--json"]) == 0
    best = json.loads(capsys.readouterr().out)
    assert main(["evaluate", str(recording), "--estimator", "paper", "--json"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert best["estimator"] == "best" and paper["estimator"] == "paper"
    for key in ("std_avg_mm", "mape_avg_pct", "mean_error_mm", "rmse_mm", "p95_error_mm",
                "valid_fraction"):
        assert key in best["overall"]
    p1 = best["positions"][0]
    assert p1["label"] == "P1" and p1["truth_mm"] == [330.0, 330.0] and p1["n"] >= 45
    for key in ("mean_mm", "std_mm", "mape_pct", "mean_error_mm", "rmse_mm", "p95_error_mm"):
        assert key in p1
    assert best["overall"]["mean_error_mm"] < 15.0
    assert best["overall"]["valid_fraction"] >= 0.95
    assert paper["overall"]["mean_error_mm"] > 3 * best["overall"]["mean_error_mm"]
    # The empty stretch: best reports nothing there, the paper triangulates the frame.
    assert best["overall"]["false_positive_fraction"] == 0.0
    assert paper["overall"]["false_positive_fraction"] == 1.0


def test_evaluate_text_tables_and_estimates_round_trip(
        recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    table = tmp_path / "est.csv"
    assert main(["evaluate", str(recording), "--write-estimates", str(table)]) == 0
    text = capsys.readouterr().out
    assert "Table 3." in text and "Table 4." in text and "P1 x" in text
    assert table.read_text().splitlines()[0] == "label,truth_x_mm,truth_y_mm,x_mm,y_mm"
    assert main(["evaluate", "--estimates", str(table), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["positions"][0]["label"] == "P1"


def test_evaluate_plot_writes_a_png(recording: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    png = tmp_path / "scatter.png"
    assert main(["evaluate", str(recording), "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_evaluate_paper_tables_csv_gives_the_papers_averages(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--estimates", str(TABLES), "--experiment", "exp2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["overall"]["std_avg_mm"] == pytest.approx(10.59, abs=0.01)
    assert out["overall"]["mape_avg_pct"] == pytest.approx(4.54, abs=0.01)


def test_evaluate_bad_input_is_one_line_and_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", str(tmp_path / "missing.jsonl")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not found" in err[0]
    assert main(["evaluate", "--estimates", str(TABLES)]) == 2
    assert "--experiment" in capsys.readouterr().err
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"type": "frame"}\n')
    assert main(["evaluate", str(bad)]) == 2
    assert "line 1" in capsys.readouterr().err


def test_calibrate_writes_a_toml_that_evaluate_applies(
        recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cal = tmp_path / "cal.toml"
    assert main(["calibrate", str(recording), "--out", str(cal), "--every", "2"]) == 0
    out = capsys.readouterr().out
    assert "residual RMS before" in out and "fits better" in out
    text = cal.read_text()
    assert "[sensors.\"left\"]" in text and "offset_mm" in text
    assert main(["evaluate", str(recording), "--calibration", str(cal), "--json"]) == 0
    calibrated = json.loads(capsys.readouterr().out)
    assert calibrated["overall"]["mean_error_mm"] < 15.0
    assert main(["calibrate", str(recording), "--out", str(cal)]) == 2  # exists, no --force
    assert "--force" in capsys.readouterr().err
    broken = tmp_path / "broken.toml"
    broken.write_text("version = [\n")
    assert main(["evaluate", str(recording), "--calibration", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
