"""The configuration model: precedence of sources and one clear message per bad value."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.cli import main
from app.config import ConfigError, load_settings


def load(**cli):
    return load_settings(cli, use_env=False, search_default_files=False)


def test_defaults_describe_the_paper_rig():
    loaded = load()
    s = loaded.settings
    assert [x.id for x in s.sensors] == ["left", "right"]
    assert [x.bus for x in s.sensors] == [1, 0]
    assert s.sensors[1].x_mm == 940.0 and s.sensors[1].yaw_deg == 135.0
    assert s.rig().baseline_mm == pytest.approx(940.0)
    assert not loaded.sensors_configured


def test_60hz_at_8x8_is_refused_with_the_chip_limit():
    with pytest.raises(ConfigError, match=r"ranging_hz = 60: at resolution 64 \(8x8\) the chip "
                       r"allows 1-15 Hz"):
        load(resolution=64, ranging_hz=60)


def test_60hz_at_4x4_is_allowed():
    assert load(resolution="4x4", ranging_hz=60).settings.ranging_hz == 60


def test_sensor_id_used_twice_is_refused():
    with pytest.raises(ConfigError, match="id 'a' is used twice"):
        load(sensors=[{"id": "a", "bus": 1}, {"id": "a", "bus": 0}])


def test_address_outside_7bit_range_is_refused_with_field_and_value():
    with pytest.raises(ConfigError) as info:
        load(sensors=[{"id": "a", "address": "0x80"}])
    assert info.value.problems == [
        "sensors[a].address = 0x80: must be a 7-bit address from 0x08 to 0x77 "
        "(from command line)"]


def test_unknown_setting_is_named():
    with pytest.raises(ConfigError, match="resolutoin: unknown setting"):
        load(resolutoin=64)


def test_precedence_cli_over_env_over_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    cfg = tmp_path / "c.toml"
    cfg.write_text("resolution = 64\nranging_hz = 10\nport = 9000\n")
    monkeypatch.setenv("TOF_TRACKER_RANGING_HZ", "12")
    loaded = load_settings({"port": 9100}, config_file=cfg)
    assert loaded.settings.resolution == 64  # file
    assert loaded.settings.ranging_hz == 12  # env beats file
    assert loaded.settings.port == 9100  # CLI beats all
    assert loaded.sources["resolution"] == str(cfg)
    assert loaded.sources["ranging_hz"] == "environment"
    assert loaded.sources["port"] == "command line"
    assert loaded.sources["host"] == "default"


def test_baseline_moves_the_default_right_sensor():
    s = load(baseline_mm=1000).settings
    assert s.sensors[1].x_mm == 1000.0


def test_baseline_disagreeing_with_explicit_sensors_is_refused():
    with pytest.raises(ConfigError, match="disagrees with the sensors, which are 940 mm apart"):
        load(baseline_mm=900, sensors=[{"id": "l", "bus": 1},
                                       {"id": "r", "bus": 0, "x_mm": 940}])


def test_same_bus_and_address_is_refused():
    with pytest.raises(ConfigError, match="'l' and 'r' share bus 1 address 0x29"):
        load(sensors=[{"id": "l", "bus": 1, "lpn_gpio": 17},
                      {"id": "r", "bus": 1, "x_mm": 940, "lpn_gpio": 27}])


def test_shared_bus_needs_an_lpn_line_per_sensor():
    with pytest.raises(ConfigError, match="'r' shares bus 1 but has no lpn_gpio"):
        load(sensors=[{"id": "l", "bus": 1, "address": 0x30, "lpn_gpio": 17},
                      {"id": "r", "bus": 1, "x_mm": 940}])


def test_shared_bus_with_lpn_and_own_addresses_is_accepted():
    s = load(sensors=[{"id": "l", "bus": 1, "address": 0x30, "lpn_gpio": 17},
                      {"id": "r", "bus": 1, "x_mm": 940, "lpn_gpio": 27}]).settings
    assert [(x.address, x.lpn_gpio) for x in s.sensors] == [(0x30, 17), (0x29, 27)]


def test_config_check_cli_reports_bad_file_and_exits_nonzero(tmp_path: Path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("resolution = 64\nranging_hz = 60\n")
    assert main(["config", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "ranging_hz = 60" in err and "Traceback" not in err


def test_config_check_accepts_the_example_file(capsys):
    example = Path(__file__).resolve().parent.parent / "app" / "tof-tracker.example.toml"
    assert main(["config", "check", str(example)]) == 0
    assert "OK" in capsys.readouterr().out


def test_config_check_rejects_broken_toml(tmp_path: Path, capsys):
    bad = tmp_path / "broken.toml"
    bad.write_text("resolution = [\n")
    assert main(["config", "check", str(bad)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_config_show_names_sources(monkeypatch: pytest.MonkeyPatch, capsys, tmp_path: Path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TOF_TRACKER_ESTIMATOR", "paper")
    assert main(["config", "show", "--port", "9001"]) == 0
    out = capsys.readouterr().out
    assert 'estimator = "paper"  # environment' in out
    assert "port = 9001  # command line" in out


def test_mirrored_sensor_setting_reaches_the_pose(tmp_path: Path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[[sensors]]\nid = "left"\nbus = 1\nmirrored = true\n'
                   '[[sensors]]\nid = "right"\nbus = 0\nx_mm = 940\nyaw_deg = 135\n')
    settings = load_settings({}, config_file=cfg, use_env=False).settings
    assert [s.pose().mirrored for s in settings.sensors] == [True, False]
    assert settings.rig().sensors[0].mirrored


def test_mirrored_that_is_not_a_boolean_is_a_config_error(tmp_path: Path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[[sensors]]\nid = "left"\nbus = 1\nmirrored = "yes"\n'
                   '[[sensors]]\nid = "right"\nbus = 0\nx_mm = 940\nyaw_deg = 135\n')
    with pytest.raises(ConfigError) as info:
        load_settings({}, config_file=cfg, use_env=False)
    # Strict: pydantic would otherwise take the string "yes" for true.
    assert info.value.problems == [
        f"sensors[left].mirrored = 'yes': must be a valid boolean (from {cfg})"]


def test_mirrored_is_shown_to_clients_and_the_3d_scene(tmp_path: Path):
    from app.web.serialize import rig_info

    cfg = tmp_path / "c.toml"
    cfg.write_text('[[sensors]]\nid = "left"\nbus = 1\nmirrored = true\n'
                   '[[sensors]]\nid = "right"\nbus = 0\nx_mm = 940\nyaw_deg = 135\n')
    rig = load_settings({}, config_file=cfg, use_env=False).settings.rig()
    assert [s["mirrored"] for s in rig_info(rig)["sensors"]] == [True, False]
