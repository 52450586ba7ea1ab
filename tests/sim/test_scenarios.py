"""Named scenarios: they build, keep time, and move their targets as documented."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.recording import Truth
from drivers.sim.scenarios import SCENARIOS, make_scenario
from drivers.sim.scene import frame_interior_mm
from tracking.frames import ZoneFrame


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_yields_both_sensors_at_the_ranging_rate(name):
    scen = make_scenario(name, seed=1, resolution=16, ranging_hz=30)
    items = list(scen.items(1.0))
    frames = [i for i in items if isinstance(i, ZoneFrame)]
    # 1 s at 30 Hz: ticks 0 .. 29 -> 30 frames per sensor, in time order.
    assert [f.sensor_id for f in frames[:2]] == ["left", "right"]
    assert sum(f.sensor_id == "left" for f in frames) == 30
    times = [f.t_s for f in frames]
    assert times == sorted(times) and times[-1] == pytest.approx(29 / 30)
    assert isinstance(items[0], Truth)  # the truth at t = 0 comes first


def test_scenario_arguments_are_checked():
    with pytest.raises(ValueError, match="unknown scenario 'x'; choose one of paper-dark"):
        make_scenario("x")
    with pytest.raises(ValueError, match="ranging_hz 30: at resolution 64 the chip allows"):
        make_scenario("walk", resolution=64, ranging_hz=30)
    with pytest.raises(ValueError, match="resolution must be 16"):
        make_scenario("walk", resolution=32)


def test_random_walk_stays_inside_the_frame_and_depends_on_the_seed():
    x0, y0, x1, y1 = frame_interior_mm()
    paths = [make_scenario("random-walk", seed=s).scene.targets[0].trajectory for s in (1, 1, 2)]
    times = np.arange(0.0, 60.0, 0.25)
    xy = [np.array([p.at(t)[1:] for t in times]) for p in paths]  # type: ignore[index]
    assert np.array_equal(xy[0], xy[1]) and not np.array_equal(xy[0], xy[2])
    # The walk's bounds keep the 50 mm cylinder 120 mm clear of the boards.
    assert xy[0][:, 0].min() >= x0 + 120 and xy[0][:, 0].max() <= x1 - 120
    assert xy[0][:, 1].min() >= y0 + 220 and xy[0][:, 1].max() <= y1 - 120
    step = np.hypot(*np.diff(xy[0], axis=0).T)
    assert step.max() <= 300.0 * 0.25 + 1e-6  # 0.3 m/s


def test_two_targets_puts_both_cylinders_in_the_scene():
    scen = make_scenario("two-targets", seed=4)
    cylinders = scen.scene.cylinders(10.0)
    assert len(cylinders) == 2
    assert (cylinders[1].x_mm, cylinders[1].y_mm) == (700.0, 750.0)
    assert scen.scene.truth(10.0) is not None and scen.scene.truth(10.0)[0] == "rw"  # type: ignore[index]
