"""Progress bars: drawn on a terminal for the long commands, never into pipes or files."""

from __future__ import annotations

import re
from pathlib import Path

from cli_support import run, run_on_terminal

PERCENT = re.compile(r"\b(\d{1,3})%")


def _percentages(screen: str, description: str) -> list[int]:
    """The percentages drawn on lines that carry ``description``, in order."""
    lines = [line for line in re.split(r"[\r\n]", screen) if description in line]
    return [int(m.group(1)) for line in lines for m in PERCENT.finditer(line)]


def test_simulate_draws_a_bar_with_scene_seconds_and_ends_on_its_summary(
        tmp_path: Path) -> None:
    out = tmp_path / "walk.jsonl.gz"
    code, stdout, screen = run_on_terminal("simulate", str(out), "--scenario", "walk",
                                           "--seconds", "120")
    assert code == 0, screen
    shown = _percentages(screen, "simulating walk")
    assert len(shown) >= 3 and shown == sorted(shown) and shown[-1] >= 95
    assert "/120.0 s" in screen  # scene seconds done of the total
    assert stdout.startswith(f"{out}: 3600 frames")


def test_evaluate_and_calibrate_draw_bars_of_the_file_read(paper_recording: Path,
                                                           tmp_path: Path) -> None:
    code, stdout, screen = run_on_terminal("evaluate", str(paper_recording))
    assert code == 0, screen
    assert _percentages(screen, f"evaluating {paper_recording.name}")
    assert "Table 3" in stdout
    code, stdout, screen = run_on_terminal("calibrate", str(paper_recording), "--out",
                                           str(tmp_path / "cal.toml"))
    assert "reading paper-dark.jsonl.gz" in screen
    assert "fitting" in screen and "sensor frames" in screen


def test_record_draws_the_firmware_upload_then_the_recording(tmp_path: Path) -> None:
    out = tmp_path / "rec.jsonl"
    code, stdout, screen = run_on_terminal("record", str(out), "--seconds", "3", "--sim",
                                           "static", "--data-dir", str(tmp_path))
    assert code == 0, screen
    for sensor in ("left", "right"):
        assert f"starting {sensor}: firmware upload" in screen
    assert re.search(r"/\d+ kB", screen)  # the image's size, in kB
    assert _percentages(screen, "recording rec.jsonl")
    assert stdout.startswith(f"{out}: ")


def test_nothing_but_results_when_stderr_is_not_a_terminal(tmp_path: Path) -> None:
    done = run("simulate", str(tmp_path / "w.jsonl"), "--scenario", "walk", "--seconds", "30")
    assert done.returncode == 0
    assert done.stderr == ""  # a log file or a pipe gets no bar and no escape codes
    assert done.stdout.count("\n") == 1
