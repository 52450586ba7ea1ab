"""The ``serve --sim`` demo, measured through the service's own scene and pipeline.

A newcomer's first look at the product: a target in view most of the time, moving like
someone walking it around (no jumps), inside the frame, and now and then an empty frame so
the "no target" state is seen too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from app.config import load_settings
from app.service.sources import SIM_DEMO_SCENARIO, sim_scene
from drivers.sim.scenarios import make_scenario
from drivers.sim.scene import frame_interior_mm
from tracking.pipeline import Pipeline

LAPS = 2


@dataclass(frozen=True)
class DemoRun:
    """Per frame pair: the truth, and what the service's pipeline reported."""

    t_s: np.ndarray
    truth_xy: np.ndarray  # nan while no target is in the scene
    in_view: np.ndarray  # the truth is inside the frame
    valid: np.ndarray
    xy: np.ndarray  # nan while no position is reported


@pytest.fixture(scope="module")
def demo() -> DemoRun:
    """Two laps of the demo as ``serve --sim`` runs it: its scene on a looping clock, the
    default settings' rig, rate and estimator, the pipeline the service builds."""
    settings = load_settings({}, use_env=False, search_default_files=False).settings
    scene, lap_s = sim_scene(settings)
    assert lap_s is not None
    pipeline = Pipeline(settings.rig(), estimator=settings.estimator)
    n = round(LAPS * lap_s * settings.ranging_hz)
    t = np.arange(n) / settings.ranging_hz
    truth = np.full((n, 2), np.nan)
    in_view = np.zeros(n, dtype=bool)
    valid = np.zeros(n, dtype=bool)
    xy = np.full((n, 2), np.nan)
    for k, t_s in enumerate(t):
        scene_t = t_s % lap_s
        frames = {sid: scene.measure(sid, settings.resolution, scene_t, seq=k)
                  for sid in scene.sensor_ids}
        result = pipeline.process(frames, float(t_s))
        now = scene.truth(scene_t)
        position = scene.targets[0].trajectory.at(scene_t)
        if position is not None:
            truth[k] = position[1:]
        in_view[k] = now is not None
        if result.valid:
            valid[k] = True
            xy[k] = (result.x_mm, result.y_mm)
    return DemoRun(t, truth, in_view, valid, xy)


def test_serve_sim_runs_the_demo_scenario() -> None:
    settings = load_settings({}, use_env=False, search_default_files=False).settings
    scene, lap_s = sim_scene(settings)
    reference = make_scenario(SIM_DEMO_SCENARIO)
    assert lap_s == reference.duration_s == 60.0
    assert scene.truth(30.0) == reference.scene.truth(30.0)


def test_a_target_is_in_view_and_tracked_most_of_the_time(demo: DemoRun) -> None:
    assert demo.in_view.mean() >= 0.88  # in the frame 92 % of each lap
    assert demo.valid.mean() >= 0.85  # and on the dashboard as a position
    assert demo.valid[demo.in_view].mean() >= 0.95  # lost only on the way in


def test_the_target_walks_and_the_tracked_position_does_not_jump(demo: DemoRun) -> None:
    truth_step = np.hypot(*np.diff(demo.truth_xy, axis=0).T)
    assert np.nanmax(truth_step) <= 450.0 / 15 + 1e-6  # at most 0.45 m/s: no teleports
    assert np.nanmedian(truth_step[truth_step > 0]) >= 250.0 / 15 - 1e-6  # and it moves
    both = demo.valid[1:] & demo.valid[:-1]
    step = np.hypot(*np.diff(demo.xy, axis=0).T)[both]
    assert step.size > 1000
    assert np.percentile(step, 99) <= 60.0
    assert np.count_nonzero(step > 100.0) <= 0.005 * step.size  # the issue saw 400-600 mm
    assert step.max() <= 300.0


def test_tracked_positions_stay_in_the_frame(demo: DemoRun) -> None:
    x0, y0, x1, y1 = frame_interior_mm()
    xy = demo.xy[demo.valid]
    outside_mm = np.maximum.reduce([x0 - xy[:, 0], xy[:, 0] - x1, y0 - xy[:, 1],
                                    xy[:, 1] - y1, np.zeros(len(xy))])
    # only while the target comes in through the open side, and never far beyond it (the
    # old demo had 31 of 244 positions outside, a person walking up to 0.8 m beyond)
    assert np.count_nonzero(outside_mm > 0) <= 0.02 * len(xy)
    assert outside_mm.max() <= 100.0


def test_every_lap_has_a_quiet_empty_stretch(demo: DemoRun) -> None:
    lap = len(demo.t_s) // LAPS
    for k in range(LAPS):
        empty = ~demo.in_view[k * lap:(k + 1) * lap]
        no_target = ~demo.valid[k * lap:(k + 1) * lap]
        assert np.count_nonzero(empty) / 15 >= 3.5  # seconds with the frame empty
        assert np.count_nonzero(empty & no_target) / 15 >= 3.0  # and shown as "no target"
