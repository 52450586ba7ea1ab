"""Fixtures of the command-line tests: one short simulated recording for the whole module."""

from __future__ import annotations

from pathlib import Path

import pytest
from cli_support import run


@pytest.fixture(scope="session")
def paper_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper's dark experiment, shortened to 9 s (4 s empty... then P1), written by
    ``tof-tracker simulate`` itself."""
    out = tmp_path_factory.mktemp("rec") / "paper-dark.jsonl.gz"
    done = run("simulate", str(out), "--scenario", "paper-dark", "--seconds", "25")
    assert done.returncode == 0, done.stderr
    return out
