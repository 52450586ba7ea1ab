"""``config check|init|show``: every problem at once, in the file's own words."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from app.cli import main
from app.config import example_config
from app.config_problems import readable_problems

ROOT = Path(__file__).resolve().parents[2]

BROKEN = """\
resolutoin = 64
resolution = 64
ranging_hz = 60
port = 8080

[[sensors]]
id = "left"
bus = 1
address = 0x99
yaw_degg = 45

[[sensors]]
id = "right"
bus = 1
address = 0x29
x_mm = 940
lpn_gpio = 27

[[sensors]]
bus = 2
"""


def _problems(capsys: pytest.CaptureFixture[str], path: Path) -> list[str]:
    err = capsys.readouterr().err
    prefix = f"tof-tracker: config error: {path}: "
    lines = err.splitlines()
    assert all(line.startswith(prefix) for line in lines), err
    return [line.removeprefix(prefix) for line in lines]


def test_check_reports_every_problem_at_once_with_ids_hex_and_suggestions(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "tof-tracker.toml"
    path.write_text(BROKEN)
    assert main(["config", "check", str(path)]) == 2
    assert sorted(_problems(capsys, path)) == sorted([
        "resolutoin: unknown setting; did you mean resolution?",
        "sensors[left].address = 0x99: must be a 7-bit address from 0x08 to 0x77",
        "sensors[left].yaw_degg: unknown setting; did you mean yaw_deg?",
        "sensors[#3].id: is required",
        # the checks between settings run in the same pass, on the values that are valid
        "ranging_hz = 60: at resolution 64 (8x8) the chip allows 1-15 Hz",
        "viser_port = 8080: must differ from port",
    ])


def test_problems_between_sensors_name_them_by_id_and_addresses_in_hex(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "c.toml"
    path.write_text('[[sensors]]\nid = "front"\nbus = 1\naddress = 0x30\n\n'
                    '[[sensors]]\nid = "back"\nbus = 1\naddress = 0x30\nx_mm = 940\n')
    assert main(["config", "check", str(path)]) == 2
    problems = _problems(capsys, path)
    assert any("'front' and 'back' share bus 1 address 0x30" in p for p in problems)
    assert any("'front' and 'back' share bus 1 but have no lpn_gpio" in p for p in problems)
    assert len(problems) == 2


def test_a_setting_far_from_any_name_lists_the_names_that_exist(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "c.toml"
    path.write_text('[[sensors]]\nid = "left"\nwobble = 1\n')
    assert main(["config", "check", str(path)]) == 2
    (line,) = _problems(capsys, path)
    assert line.startswith("sensors[left].wobble: unknown setting; the settings here are id, "
                           "bus, address, lpn_gpio")


def test_check_reads_the_file_alone_whatever_the_environment_says(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TOF_TRACKER_RESOLUTION", "not-a-number")
    path = tmp_path / "c.toml"
    path.write_text("resolution = 64\nranging_hz = 10\n")
    assert main(["config", "check", str(path)]) == 0
    assert capsys.readouterr().out.startswith(f"{path}: OK (2 sensors, resolution 64, 10 Hz")


class _Broker(BaseModel):
    model_config = ConfigDict(extra="forbid")
    host: str | None = None
    port: int = Field(1883, ge=1, le=65535)


class _Zone(BaseModel):
    model_config = ConfigDict(extra="forbid")
    id: str
    points_mm: list[tuple[float, float]]
    hold_s: float = 0.0


class _Sections(BaseModel):
    """A stand-in for sections other modules add: a table, an array of tables, a map."""

    model_config = ConfigDict(extra="forbid")
    mqtt: _Broker = Field(default_factory=_Broker)
    zones: list[_Zone] = Field(default_factory=list)
    rooms: dict[str, _Zone] | None = None


def test_nested_sections_are_checked_from_the_models_not_a_list_of_names() -> None:
    data = tomllib.loads("""\
[mqtt]
hots = "broker.lan"
port = 0

[[zones]]
id = "desk"
points_mm = [[0, 0], [100, 0], [100, 100]]
hold = 2

[rooms.kitchen]
id = "k"
points_mm = []
hold_sec = 1
""")
    with pytest.raises(ValidationError) as info:
        _Sections.model_validate(data)
    lines = readable_problems(info.value.errors(), data, _Sections, {"mqtt": "c.toml"})
    assert sorted(lines) == sorted([
        "mqtt.hots: unknown setting (from c.toml); did you mean host?",
        "mqtt.port = 0: must be greater than or equal to 1 (from c.toml)",
        "zones[desk].hold: unknown setting; did you mean hold_s?",
        "rooms.kitchen.hold_sec: unknown setting; did you mean hold_s?",
    ])


def test_init_writes_the_shipped_example_which_check_accepts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["config", "init"]) == 0  # ./tof-tracker.toml: the first place searched
    written = tmp_path / "tof-tracker.toml"
    assert written.read_text() == example_config()
    assert "#" in written.read_text().splitlines()[0]  # commented, not a bare dump
    assert main(["config", "check", str(written)]) == 0
    capsys.readouterr()
    assert main(["config", "init"]) == 2  # never clobbers an edited file by accident
    assert "exists; pass --force" in capsys.readouterr().err
    assert main(["config", "init", "-"]) == 0
    assert capsys.readouterr().out == example_config()


def test_the_example_is_package_data_so_pip_installs_it() -> None:
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    shipped = pyproject["tool"]["setuptools"]["package-data"]["app"]
    assert "tof-tracker.example.toml" in shipped
    assert (ROOT / "app" / "tof-tracker.example.toml").read_text() == example_config()


def test_show_without_a_file_says_where_it_looked(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    if Path("/etc/tof-tracker/config.toml").exists():
        pytest.skip("this machine has a system-wide config file")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("TOF_TRACKER_CONFIG", raising=False)
    assert main(["config", "show"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith(f"# config file: none found; looked for {tmp_path}/tof-tracker.toml"
                            ", /etc/tof-tracker/config.toml")
    assert "tof-tracker config init" in first
