"""/api/health says in words what best's rig learner found about the rig (issue 13)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient
from svc_helpers import FAST_BACKOFF, make_settings, wait_for

from app.service.sources import sim_rig
from app.web.main import create_app
from drivers.sim.motion import Schedule, Segment
from drivers.sim.scene import Scene, SensorError
from drivers.sim.targets import SimTarget


def test_health_names_an_upside_down_sensor_and_what_to_set(tmp_path: Path,
                                                            firmware: Any) -> None:
    # Sensor "right" is mounted upside down; nothing tells the service. The frame is
    # empty for 3 s (the background), then a target stands 15 deg off both sensors' axes:
    # the two sensors' views disagree unless right's zone grid is read turned. Health must
    # say so, with the setting to change.
    settings = make_settings(tmp_path)
    target = SimTarget(Schedule((Segment(0.0, 3.0, None, None),
                                 Segment(3.0, 1e6, "T", (700.0, 420.0)))))
    scene = Scene.paper_rig(targets=[target],
                            sensor_errors={"right": SensorError(roll_deg=180.0)})
    rig = sim_rig(settings, firmware, scene=scene, duration_s=1e6)
    app = create_app(settings, "sim", sources=lambda: rig.sources, backoff=FAST_BACKOFF)
    with TestClient(app) as client:
        body = wait_for(client, lambda b: any("right" in m and "upside down" in m
                                              for m in b["rig"]["messages"]),
                        timeout_s=30.0)
        rig_doc = body["rig"]
        assert rig_doc["sensors"]["right"]["orientation"] == "upside_down"
        assert rig_doc["sensors"]["left"]["orientation"] == "upright"
        message = next(m for m in rig_doc["messages"] if "right" in m)
        assert "set roll_deg = 180" in message and "better" in message
        # Once the grid is read the right way the position is where the target stands.
        pos = wait_for(client, lambda b: b["valid"] and abs(b["x_mm"] - 700.0) < 30.0
                       and abs(b["y_mm"] - 420.0) < 30.0, "/api/position", timeout_s=15.0)
        assert pos["estimator"] == "best"
