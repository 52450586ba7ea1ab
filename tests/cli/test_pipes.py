"""A reader that stops early (``| head``) ends the command quietly: no traceback, status 141."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from cli_support import clean_env, console_script, run_into_closed_pipe


@pytest.mark.parametrize("args", [("config", "show"), ("config", "show", "--json")],
                         ids=" ".join)
def test_output_into_a_closed_pipe_ends_quietly(args: tuple[str, ...], tmp_path: Path) -> None:
    done = run_into_closed_pipe(*args, cwd=tmp_path)
    assert done.returncode == 141, done.stderr
    assert done.stderr == ""  # not a traceback, not "Exception ignored ... BrokenPipeError"


@pytest.mark.parametrize("args", [("--help",), ("simulate", "--help")], ids=" ".join)
def test_help_into_a_closed_pipe_ends_quietly(args: tuple[str, ...]) -> None:
    done = run_into_closed_pipe(*args)
    # argparse itself drops a write that fails; either way nothing lands on stderr
    assert done.returncode in (0, 141) and done.stderr == ""


def test_evaluate_json_into_a_closed_pipe_ends_quietly(paper_recording: Path) -> None:
    done = run_into_closed_pipe("evaluate", str(paper_recording), "--json")
    assert done.returncode == 141 and done.stderr == ""


def test_evaluate_json_into_head_gives_head_its_bytes_and_no_traceback(
        paper_recording: Path) -> None:
    # the issue's own command line, through a real shell pipe
    shell = subprocess.run(
        ["bash", "-o", "pipefail", "-c",
         f"'{console_script()}' evaluate '{paper_recording}' --json | head -c 600"],
        capture_output=True, text=True, timeout=120, env=clean_env())
    assert len(shell.stdout) == 600 and shell.stdout.startswith('{"estimator": "best"')
    assert "Traceback" not in shell.stderr and "Error" not in shell.stderr
    # 141 when head left before the end, 0 when the whole object fitted the pipe's buffer
    assert shell.returncode in (0, 141)


def test_a_reader_that_keeps_reading_gets_everything(paper_recording: Path) -> None:
    done = subprocess.run([console_script(), "evaluate", str(paper_recording), "--json"],
                          capture_output=True, text=True, timeout=120, env=clean_env())
    assert done.returncode == 0
    data = json.loads(done.stdout)
    assert [p["label"] for p in data["positions"]] == ["P1", "P2"]
