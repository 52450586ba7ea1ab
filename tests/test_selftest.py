"""``tof-tracker selftest`` end to end on the emulator, the hand steps scripted."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main
from app.config import Settings
from app.selftest.hand_scene import HandScene
from app.selftest.runner import SelftestIO, run_selftest
from drivers.emulator import EmulatedBus, ManualClock
from drivers.firmware import load_firmware
from drivers.recording import open_recording
from drivers.sim.scene import Scene
from drivers.vl53l7cx import VL53L7CX


def _run(tmp_path: Path, mounting: dict[str, str] | None = None):
    clock = ManualClock()
    hand = HandScene(Scene.paper_rig(lighting="dark"), mounting)
    firmware = load_firmware(use_env=False)
    buses = {sid: EmulatedBus(hand, sid, clock=clock) for sid in ("left", "right")}
    prompts: list[str] = []
    placed: list[tuple[str, str | None]] = []

    def place(sensor: str, half: str | None) -> None:
        placed.append((sensor, half))
        hand.place(sensor, half)

    io = SelftestIO(prompt=lambda text: prompts.append(text) or "", say=lambda _t: None,
                    hand=place, sleep=clock.advance, monotonic=clock)
    result = run_selftest(Settings(), lambda cfg: VL53L7CX(
        buses[cfg.id], bus_label=cfg.id, firmware=firmware, sleep=clock.advance,
        monotonic=clock), io, tmp_path, seconds_per_config=1.0, record_s=2.0)
    return result, prompts, placed, clock


def test_selftest_passes_on_a_correctly_mounted_rig(tmp_path):
    result, prompts, placed, clock = _run(tmp_path)
    assert result["passed"] is True
    assert prompts[0].startswith("Cover the TOP half of sensor left")
    assert prompts[1].startswith("Cover the LEFT half of sensor left")
    assert placed[:2] == [("left", "top"), ("left", None)]
    for sid in ("left", "right"):
        r = result["sensors"][sid]
        # 1 MHz wire: the 86016-byte upload takes ~0.8 s, so ~950 kHz effective
        assert 0.75 < r["upload_s"] < 0.9 and 850 < r["effective_bus_khz"] < 1000
        assert 0.9 < r["boot_s"] < 1.3
        assert [(x["zones"], x["hz"]) for x in r["ranging"]] == [
            (16, 15), (16, 30), (16, 60), (64, 5), (64, 10), (64, 15)]
        for row in r["ranging"]:
            assert row["corrupt"] == 0 and row["duplicate"] == 0
            assert row["frames"] + row["missed"] >= row["expected"] - 2
        assert r["orientation"]["ok"] is True
        assert r["orientation"]["top_step"]["half"] == "top"
        assert r["orientation"]["top_step"]["match"] == 1.0
        assert r["orientation"]["left_step"]["half"] == "left"
    # the whole check in under two minutes of (virtual) time on the wire
    assert clock() < 120
    rec = open_recording(tmp_path / "recording.jsonl")
    frames = list(rec)
    assert result["recording_frames"] == len(frames) >= 2 * 15 * 2 - 4
    assert {f.sensor_id for f in frames} == {"left", "right"}


@pytest.mark.parametrize(("mounting", "text"), [("rotated_180", "rotated 180 degrees"),
                                                ("mirrored_lr", "mirrored left-right")])
def test_selftest_finds_a_wrongly_mounted_sensor(tmp_path, mounting, text):
    result, _prompts, _placed, _clock = _run(tmp_path, {"right": mounting})
    assert result["passed"] is False
    assert result["sensors"]["left"]["orientation"]["ok"] is True
    right = result["sensors"]["right"]["orientation"]
    assert right["ok"] is False and right["mounting"] == text


def test_selftest_cli_writes_the_report_and_recording(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("sys.stdin.isatty", lambda: False, raising=False)
    code = main(["selftest", "--sim", "--no-hand", "--seconds", "0.3", "--out",
                 str(tmp_path / "st")])
    out = capsys.readouterr().out
    report = json.loads((tmp_path / "st" / "report.json").read_text())
    # real time: a frame a machine stall costs counts as missed, which passes (so does one
    # torn read per configuration); the emulator's own rendering no longer tears any
    assert code == 0, out
    assert report["passed"] is True and report["recording_frames"] > 0
    assert all(r["found"] and len(r["ranging"]) == 6 for r in report["sensors"].values())
    assert "Attach this folder" in (tmp_path / "st" / "report.txt").read_text()
    assert "WARNING firmware: ST's VL53L5CX image" in out


def test_selftest_rejects_a_bad_duration(capsys):
    assert main(["selftest", "--sim", "--seconds", "0"]) != 0
    assert "--seconds 0: must be more than 0" in capsys.readouterr().err
