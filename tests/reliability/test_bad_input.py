"""Bad input refused with a clear error, and nothing lost: config, recordings, firmware."""

from __future__ import annotations

import gzip
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from rel_support import ObservedService, free_port, observed_service

from app.cli import main
from drivers.firmware import FirmwareBundle

# --- PUT /api/config ---------------------------------------------------------------------

BAD_CONFIG: list[tuple[Any, str]] = [
    ({"ranging_hz": 100}, "ranging_hz"),          # 4x4 allows 1-60 Hz
    ({"ranging_hz": "fast"}, "ranging_hz"),
    ({"resolution": 32}, "resolution"),           # zone count: 16 or 64
    ({"estimator": "magic"}, "estimator"),
    ({"target_radius_mm": -5}, "target_radius_mm"),
    ({"integration_time_ms": 0}, "integration_time_ms"),
    ({"no_such_setting": 1}, "no_such_setting"),
    ({"port": 9000}, "port"),                      # not changeable at run time
    ({"resolution": 64, "ranging_hz": 60}, "ranging_hz"),  # 8x8 allows at most 15 Hz
]


def _put(obs: ObservedService, body: Any) -> Any:
    return obs.client.put("/api/config", json=body)


@pytest.fixture
def obs(tmp_path: Path, firmware: Any) -> Any:
    with observed_service(tmp_path, firmware) as running:
        running.wait_healthy()
        yield running


def test_bad_config_is_rejected_naming_the_field(obs: ObservedService) -> None:
    before = obs.client.get("/api/config").json()
    for body, field in BAD_CONFIG:
        response = _put(obs, body)
        assert response.status_code == 422, (body, response.text)
        err = response.json()
        assert err["error"] == "invalid"
        assert field in err["fields"], (body, err)
        assert field in err["detail"]
        # the running config is exactly as it was
        assert obs.client.get("/api/config").json() == before, body
    # ... and so is acquisition: same zones, both sensors still delivering
    frames = obs.health()["sensors"]["left"]["frames"]
    obs.wait(lambda: obs.health()["sensors"]["left"]["frames"] > frames + 3, "left frames")
    assert obs.client.get("/api/frames/latest").json()["sensors"]["left"]["resolution"] == 16
    assert obs.service.acquisition.settings.ranging_hz == before["ranging_hz"]


@pytest.mark.parametrize("body", [[1, 2], "estimator", 7, None])
def test_non_object_config_body_is_refused(obs: ObservedService, body: Any) -> None:
    before = obs.client.get("/api/config").json()
    response = _put(obs, body)
    assert response.status_code == 422
    assert obs.client.get("/api/config").json() == before


def test_a_good_config_change_after_bad_ones_applies(obs: ObservedService) -> None:
    assert _put(obs, {"ranging_hz": 100}).status_code == 422
    response = _put(obs, {"estimator": "paper", "ranging_hz": 10})
    assert response.status_code == 200
    assert obs.client.get("/api/config").json()["ranging_hz"] == 10
    obs.wait(lambda: obs.position()["estimator"] == "paper", "the paper estimator in use")


# --- recordings: evaluate and serve --replay ------------------------------------------------

def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    code = main(list(argv))
    err = capsys.readouterr().err
    return code, err


@pytest.fixture(scope="module")
def good_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "good.jsonl"
    code = main(["simulate", str(path), "--scenario", "paper-dark", "--seconds", "2"])
    assert code == 0 and path.stat().st_size > 1000
    return path


def _damaged(good: Path, tmp_path: Path) -> dict[str, tuple[Path, str]]:
    """name -> (file, words the error must contain)."""
    lines = good.read_bytes().splitlines(keepends=True)
    out: dict[str, tuple[Path, str]] = {}

    def put(name: str, data: bytes, words: str) -> None:
        path = tmp_path / name
        path.write_bytes(data)
        out[name] = (path, words)

    body = b"".join(lines)
    put("cut-mid-line.jsonl", body[: len(body) - len(lines[-1]) // 2], f"line {len(lines)}")
    put("empty.jsonl", b"", "line 1")
    put("no-header.jsonl", b"".join(lines[1:]), "line 1")
    put("garbage-line.jsonl", b"".join([*lines[:5], b"\x00\xffnot json\n", *lines[5:]]),
        "line 6")
    put("short-grid.jsonl", b"".join([*lines[:3], lines[3].replace(b"[", b"[1,", 1),
                                      *lines[4:]]), "line 4")
    packed = gzip.compress(body)
    put("cut.jsonl.gz", packed[: len(packed) // 2], "line")
    put("not-gzip.jsonl.gz", body, "line 1")
    return out


def test_evaluate_damaged_recording_is_one_clear_line(good_recording: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    for name, (path, words) in _damaged(good_recording, tmp_path).items():
        code, err = _cli(capsys, "evaluate", str(path))
        assert code == 2, (name, err)
        assert "Traceback" not in err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("tof-tracker: error:"), (name, err)
        assert words in lines[0], (name, lines[0])


def test_serve_replay_damaged_recording_is_one_clear_line(good_recording: Path,
                                                          tmp_path: Path) -> None:
    """Through the console entry point, as a user runs it (the replay is checked before
    anything listens: these never reach uvicorn)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("TOF_TRACKER_")}
    env["TOF_TRACKER_DATA_DIR"] = str(tmp_path / "state")
    damaged = _damaged(good_recording, tmp_path)
    for name in ("cut-mid-line.jsonl", "garbage-line.jsonl", "cut.jsonl.gz", "empty.jsonl"):
        path, words = damaged[name]
        proc = subprocess.run(
            [sys.executable, "-m", "app", "serve", "--replay", str(path), "--no-3d",
             "--port", str(free_port())], cwd=tmp_path, env=env, capture_output=True, text=True,
            timeout=60)
        assert proc.returncode == 2, (name, proc.stderr)
        assert "Traceback" not in proc.stderr
        assert f"--replay {path}" in proc.stderr and words in proc.stderr, proc.stderr


def test_evaluate_missing_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, err = _cli(capsys, "evaluate", str(tmp_path / "nope.jsonl"))
    assert code == 2 and "Traceback" not in err and "nope.jsonl" in err


# --- firmware ------------------------------------------------------------------------------

def test_wrong_firmware_path_is_a_clear_cli_error(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    env_before = os.environ.pop("TOF_TRACKER_FIRMWARE", None)
    try:
        missing = tmp_path / "no-such-firmware"
        code, err = _cli(capsys, "serve", "--sim", "--no-3d", "--firmware", str(missing),
                         "--data-dir", str(tmp_path))
        assert code == 2 and "Traceback" not in err
        assert str(missing) in err and "does not exist" in err
        junk = tmp_path / "junk.bin"
        junk.write_bytes(b"\x00" * 1000)
        code, err = _cli(capsys, "serve", "--sim", "--no-3d", "--firmware", str(junk),
                         "--data-dir", str(tmp_path))
        assert code == 2 and "Traceback" not in err and "junk.bin" in err
    finally:
        if env_before is not None:
            os.environ["TOF_TRACKER_FIRMWARE"] = env_before


def test_firmware_import_of_a_wrong_file(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    c_file = tmp_path / "vl53l7cx_buffers.h"
    c_file.write_text("const unsigned char not_the_firmware[] = { 0x01, 0x02 };\n")
    code, err = _cli(capsys, "firmware", "import", str(c_file), "--data-dir", str(tmp_path))
    assert code == 2 and "Traceback" not in err
    assert "vl53l7cx_buffers.h" in err and "no array" in err


def test_an_image_the_chip_rejects_fails_the_sensor_without_retrying(
        tmp_path: Path, firmware: Any) -> None:
    """Right sizes, wrong dialect: ST's ULD 1.x image declared as 2.x. The chip runs it (a
    chip runs any complete image) but ignores the 2.x output list, so its own frame size
    (DCI 0x5440) cannot be the driver's blocks plus any footer. No retry can fix that, so
    both sensors go to ``failed`` at once (errors stay 0: it is not a bus fault), the
    service stays up and says why."""
    wrong = FirmwareBundle(firmware.image, firmware.default_config, firmware.xtalk,
                           firmware.nvm_cmd, "2.x", 24, "a mis-declared image",
                           "user image (2.x)")
    with observed_service(tmp_path, wrong) as obs:
        obs.wait(lambda: all(s["state"] == "failed" for s in obs.health()["sensors"].values()),
                 "both sensors failed on the wrong image")
        response = obs.client.get("/api/health")
        assert response.status_code == 503
        for sensor in response.json()["sensors"].values():
            assert "firmware" in sensor["last_error"].lower(), sensor["last_error"]
            assert sensor["frames"] == 0 and sensor["retry_in_s"] is None
        assert obs.position()["valid"] is False
        assert [r for r in obs.retries] == []  # no backoff loop on an unfixable fault
