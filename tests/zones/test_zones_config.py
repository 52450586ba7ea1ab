"""``[[zones]]`` and ``[history]`` in the config file and the environment."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from app.config import ConfigError, load_settings, validate_config_file

GOOD = """
[[zones]]
id = "desk"
name = "Desk"
kind = "presence"
points_mm = [[150, 450], [450, 450], [450, 800], [150, 800]]

[[zones]]
id = "door"
kind = "entry"
points_mm = [[0, 900], [940, 900], [940, 1100], [0, 1100]]
margin_mm = 80
hold_s = 0.5

[history]
rate_hz = 2
retention_days = 7
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "tof-tracker.toml"
    path.write_text(text)
    return path


def test_zones_and_history_load_with_their_defaults(tmp_path: Path) -> None:
    settings = validate_config_file(write(tmp_path, GOOD))
    desk, door = settings.zones
    assert desk.label == "Desk" and door.label == "door"  # the name defaults to the id
    assert desk.margin_mm == 50.0 and desk.hold_s == 2.0
    assert door.margin_mm == 80.0 and door.hold_s == 0.5
    assert desk.to_zone().points_mm == ((150, 450), (450, 450), (450, 800), (150, 800))
    assert settings.history.rate_hz == 2.0 and settings.history.retention_days == 7.0
    assert settings.history.max_mb == 200.0 and settings.history.enabled


@pytest.mark.parametrize(("zones", "message"), [
    ('[[zones]]\nid = "sofa"\nkind = "presence"\npoints_mm = [[0, 0], [100, 0]]',
     "zones[sofa].points_mm: has 2 points; a zone needs at least 3 corners"),
    ('[[zones]]\nid = "bow"\nkind = "presence"\n'
     'points_mm = [[0, 0], [300, 300], [300, 0], [0, 300]]',
     "zones[bow].points_mm: edges 1 and 3 cross"),
    ('[[zones]]\nid = "shed"\nkind = "presence"\n'
     'points_mm = [[5000, 5000], [5200, 5000], [5200, 5200]]',
     "zones[shed].points_mm: entirely outside what the sensors can see"),
    ('[[zones]]\nid = "a"\nkind = "presence"\npoints_mm = [[0, 0], [300, 0], [0, 300]]\n'
     '[[zones]]\nid = "a"\nkind = "exclusion"\npoints_mm = [[0, 0], [200, 0], [0, 200]]',
     "zones[a].id: used by zones #1 and #2; each zone needs its own id"),
    ('[[zones]]\nid = "x"\nkind = "presence"\npoints_mm = [[0, 0], [300, 0], [0, 300]]\n'
     'hold_s = -1', "zones[x].hold_s = -1: must be greater than or equal to 0"),
    ('[[zones]]\nid = "k"\nkind = "room"\npoints_mm = [[0, 0], [300, 0], [0, 300]]',
     "zones[k].kind = 'room': must be 'presence', 'entry' or 'exclusion'"),
    ('[history]\nrate_hz = 100', "history.rate_hz = 100: must be less than or equal"),
])
def test_bad_zones_are_one_clear_line_naming_the_zone(tmp_path: Path, zones: str,
                                                      message: str) -> None:
    with pytest.raises(ConfigError) as err:
        validate_config_file(write(tmp_path, zones))
    assert len(err.value.problems) == 1
    assert message in err.value.problems[0]


def test_config_check_exits_non_zero_with_the_zone_named(tmp_path: Path) -> None:
    path = write(tmp_path, '[[zones]]\nid = "sofa"\nkind = "presence"\n'
                           'points_mm = [[0, 0], [100, 0]]')
    run = subprocess.run([sys.executable, "-m", "app", "config", "check", str(path)],
                         capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert run.returncode != 0
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "zones[sofa].points_mm" in lines[0]
    assert "Traceback" not in run.stderr
    ok = subprocess.run([sys.executable, "-m", "app", "config", "check",
                         str(write(tmp_path, GOOD))], capture_output=True, text=True,
                        cwd=tmp_path, timeout=60)
    assert ok.returncode == 0 and "2 zones" in ok.stdout


def test_zones_and_history_from_the_environment(monkeypatch: pytest.MonkeyPatch,
                                                tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TOF_TRACKER_ZONES", '[{"id": "desk", "kind": "presence", '
                       '"points_mm": [[150, 450], [450, 450], [450, 800]]}]')
    monkeypatch.setenv("TOF_TRACKER_HISTORY__MAX_MB", "50")
    settings = load_settings(search_default_files=False).settings
    assert [z.id for z in settings.zones] == ["desk"]
    assert settings.history.max_mb == 50.0 and settings.history.rate_hz == 5.0
