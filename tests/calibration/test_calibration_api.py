"""``/api/calibration``: the wizard's session, capture and fit jobs, apply, undo, restart.

The test is the person at the rig: it puts the simulated target on each spot (or takes it
away) before asking for the capture, exactly as the dashboard's wizard tells a user to.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from zone_support import MovableTarget, movable_scene, zone_service

from app.calibration.control import CALIBRATION_FILE


def _job(client: TestClient, response: Any, timeout_s: float = 120.0) -> dict[str, Any]:
    assert response.status_code == 202, response.json()
    location = response.headers["location"]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job: dict[str, Any] = client.get(location).json()
        if job["state"] in ("done", "failed", "cancelled"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {location} did not end")


def _capture_all(client: TestClient, target: MovableTarget,
                 order: list[int] | None = None) -> list[dict[str, Any]]:
    """Empty frame, then each spot; ``order`` puts the target on other spots (mislabelled)."""
    spots = client.post("/api/calibration/session", json={}).json()["session"]["spots"]
    target.xy = None
    time.sleep(0.3)
    assert _job(client, client.post("/api/calibration/capture", json={"spot": None}))[
        "state"] == "done"
    for i, spot in enumerate(spots):
        where = spots[order[i]] if order else spot
        target.xy = (where["x_mm"], where["y_mm"])
        time.sleep(0.4)
        job = _job(client, client.post("/api/calibration/capture",
                                       json={"spot": spot["label"]}))
        assert job["state"] == "done", job
        assert job["result"]["spot"] == spot["label"] and job["result"]["pairs"] == 30
    return list(spots)


def test_nothing_without_a_session_and_a_bad_spot_is_named(tmp_path: Path,
                                                           firmware: Any) -> None:
    scene, _target = movable_scene()
    with zone_service(tmp_path, firmware, scene=scene) as client:
        state = client.get("/api/calibration").json()
        assert state["available"] and state["session"] is None
        assert state["applied"]["source"] == "none"
        refused = client.post("/api/calibration/capture", json={"spot": "P1"})
        assert refused.status_code == 409 and "start one" in refused.json()["detail"]
        session = client.post("/api/calibration/session", json={}).json()["session"]
        # five spots inside the frame: the paper's four (330|660 on its 940 mm baseline)
        # and one near the middle
        assert [(s["x_mm"], s["y_mm"]) for s in session["spots"]] == [
            (330.0, 330.0), (660.0, 330.0), (330.0, 660.0), (660.0, 660.0), (490.0, 490.0)]
        assert not session["ready"] and "at least 3" in session["missing"]
        bad = client.post("/api/calibration/capture", json={"spot": "P9"})
        assert bad.status_code == 422 and "P1, P2, P3, P4, P5" in bad.json()["detail"]
        early = client.post("/api/calibration/fit")
        assert early.status_code == 409 and "0 of the spots captured" in early.json()["detail"]
        twins = client.post("/api/calibration/session", json={"spots": [
            {"label": "A", "x_mm": 300, "y_mm": 300}, {"label": "A", "x_mm": 600, "y_mm": 300},
            {"label": "B", "x_mm": 450, "y_mm": 600}]})
        assert twins.status_code == 422 and "share a label" in twins.json()["detail"]
        assert client.post("/api/calibration/apply", json={"fit_id": "x"}).status_code == 409


def test_capture_fit_apply_survives_a_restart_and_undo(tmp_path: Path, firmware: Any) -> None:
    scene, target = movable_scene()
    with zone_service(tmp_path, firmware, scene=scene) as client:
        _capture_all(client, target)
        fit = _job(client, client.post("/api/calibration/fit"))
        assert fit["state"] == "done", fit
        result = fit["result"]
        assert result["accepted"] and result["problems"] == []
        assert len(result["spots"]) == 5 and result["used_empty_frame"]
        for spot in result["spots"]:
            # the simulator's ideal rig: every spot is found within a few cm, with the fit
            # and with the fit made without it
            assert spot["error_after_mm"] is not None and spot["error_after_mm"] < 40.0
            assert spot["error_left_out_mm"] is not None and spot["error_left_out_mm"] < 60.0
        assert result["rms_after_mm"] <= result["rms_before_mm"] + 0.5
        assert set(result["calibration"]["sensors"]) == {"left", "right"}
        # shown, not applied
        assert client.get("/api/calibration").json()["applied"]["source"] == "none"
        assert not (tmp_path / CALIBRATION_FILE).exists()
        applied = client.post("/api/calibration/apply", json={"fit_id": result["fit_id"]})
        assert applied.status_code == 200, applied.json()
        body = applied.json()["applied"]
        assert body["source"] == "dashboard"
        assert body["calibration"] == result["calibration"]
        assert (tmp_path / CALIBRATION_FILE).is_file()
        # the rig the pages draw is the calibrated one (the fitted baseline)
        with client.websocket_connect("/ws") as ws:
            hello = ws.receive_json()
        assert hello["rig"]["baseline_mm"] == pytest.approx(
            result["calibration"]["baseline_mm"], abs=0.2)
        # a new capture makes the fit out of date: it can no longer be applied
        target.xy = (330.0, 330.0)
        _job(client, client.post("/api/calibration/capture", json={"spot": "P1"}))
        stale = client.post("/api/calibration/apply", json={"fit_id": result["fit_id"]})
        assert stale.status_code == 409 and "out of date" in stale.json()["detail"]
    # a restart uses it again
    scene, _target = movable_scene()
    with zone_service(tmp_path, firmware, scene=scene) as client:
        state = client.get("/api/calibration").json()
        assert state["applied"]["source"] == "dashboard"
        assert state["applied"]["calibration"]["sensors"] == result["calibration"]["sensors"]
        undone = client.delete("/api/calibration/applied")
        assert undone.status_code == 200 and undone.json()["applied"]["source"] == "none"
        assert not (tmp_path / CALIBRATION_FILE).exists()
        again = client.delete("/api/calibration/applied")
        assert again.status_code == 409


def test_calibration_and_background_captures_exclude_each_other(tmp_path: Path,
                                                                firmware: Any) -> None:
    scene, _target = movable_scene()
    with zone_service(tmp_path, firmware, scene=scene) as client:
        client.post("/api/calibration/session", json={})
        running = client.post("/api/calibration/capture", json={"spot": None})
        assert running.status_code == 202
        blocked = client.post("/api/background")
        assert blocked.status_code == 409 and blocked.json()["job"]["id"] == running.json()["id"]
        _job(client, running)
        background = client.post("/api/background")
        assert background.status_code == 202
        blocked = client.post("/api/calibration/capture", json={"spot": None})
        assert blocked.status_code == 409
        _job(client, background)


def test_a_replay_is_not_calibrated_from_the_dashboard(tmp_path: Path) -> None:
    from app.calibration.control import CalibrationControl
    from app.service.control import ControlError
    from tracking.geometry import Rig

    async def rebuild() -> None:
        raise AssertionError("nothing to rebuild")

    control = CalibrationControl(tmp_path, rig=Rig.paper, rebuild=rebuild, started_with=None,
                                 mode="replay")
    with pytest.raises(ControlError, match="calibrate FILE") as info:
        control.new_session()
    assert info.value.status == 409
    assert control.describe()["available"] is False
