"""Plausible output only: no position outside the area, none implying a run, no phantom."""

from __future__ import annotations

import math

from drivers.sim.motion import Schedule, Segment
from drivers.sim.scene import Scene
from drivers.sim.targets import SimTarget
from tracking.geometry import Rig
from tracking.pipeline import Pipeline
from tracking.plausibility import OutputGuard, PlausibilityConfig


def test_guard_refuses_outside_the_area_and_faster_than_a_person() -> None:
    guard = OutputGuard((0.0, 0.0, 1000.0, 1000.0), PlausibilityConfig(max_speed_mm_s=3000.0))
    assert guard.reject(0.0, 1200.0, 500.0) == "outside_area"
    assert guard.reject(0.0, 500.0, 500.0) is None
    # 330 mm in one 15 Hz frame is 5 m/s: refused, and the last valid position stays.
    assert guard.reject(1 / 15, 830.0, 500.0) == "jump"
    # Two frames after the last valid one the move is 2.5 m/s: a person can.
    assert guard.reject(2 / 15, 830.0, 500.0) is None
    # After a long gap anything inside the area is new.
    assert guard.reject(5.0, 100.0, 100.0) is None


def test_a_target_carried_to_a_new_spot_never_shows_a_run() -> None:
    # The paper's experiment: the target jumps 330 mm between two frames. Between any two
    # consecutive valid positions no speed above 3 m/s may appear, and the target must be
    # found at the new spot within a few frames.
    target = SimTarget(Schedule((Segment(0.0, 2.0, None, None),
                                 Segment(2.0, 5.0, "P1", (330.0, 330.0)),
                                 Segment(5.0, 8.0, "P2", (660.0, 330.0)))))
    scene = Scene.paper_rig(targets=[target], physics="ideal", seed=4)
    pipe = Pipeline(Rig.paper(resolution=64))
    last = None
    valid_at_p2 = []
    for k in range(int(8.0 * 15)):
        t = k / 15.0
        frames = {s: scene.measure(s, 64, t, seq=k) for s in ("left", "right")}
        r = pipe.process(frames, t)
        if not r.valid:
            continue
        assert r.x_mm is not None and r.y_mm is not None
        if last is not None and t - last[0] < 1.0:
            speed = math.hypot(r.x_mm - last[1], r.y_mm - last[2]) / (t - last[0])
            assert speed <= 3000.0 + 1e-6, (t, speed)
        last = (t, r.x_mm, r.y_mm)
        if t >= 5.0:
            valid_at_p2.append(t)
    assert valid_at_p2 and valid_at_p2[0] < 5.0 + 6 / 15.0  # back within 6 frames
    assert last is not None and math.hypot(last[1] - 660.0, last[2] - 330.0) < 10.0


def test_empty_frames_give_no_position() -> None:
    scene = Scene.paper_rig(None, physics="ideal", seed=2)
    pipe = Pipeline(Rig.paper(resolution=64))
    valid = sum(pipe.process({s: scene.measure(s, 64, k / 15.0, seq=k)
                              for s in ("left", "right")}, k / 15.0).valid for k in range(90))
    assert valid == 0
