"""best learns the rig from the scene: one test per deviation the header does not state.

Each test simulates the paper's frame with one deviation (drivers/sim: SensorError, the
world's Physics), empty for 2 s and then the target at three spots off both sensors' axes,
and runs the pipeline exactly as evaluate does: frames only, the header's rig. What the
learner found must be right (and said in words), and positions in the second half of each
spot, once it has learned, must be close to the truth.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pytest

from drivers.sim.motion import Schedule, Segment, Still
from drivers.sim.physics import Physics, physics_preset
from drivers.sim.scene import Scene, SensorError
from drivers.sim.targets import SimTarget
from tracking.geometry import Rig, local_axial_rays, rotation_matrix
from tracking.layout import ZoneLayout
from tracking.pipeline import Pipeline
from tracking.rig_learning import LearnedRig, LearnerConfig

SPOTS = (("A", (700.0, 400.0)), ("B", (280.0, 450.0)), ("C", (600.0, 800.0)))
"""Off both sensors' axes (10-22 deg), so that each sensor's grid orientation shows."""
EMPTY_S, HOLD_S, HZ = 2.0, 6.0, 15.0
IDEAL = physics_preset("ideal")


@dataclass
class Outcome:
    learned: LearnedRig
    messages: list[str]
    settled_error_mm: dict[str, float]
    """Mean error per spot over the second half of its frames."""
    valid_fraction: float
    empty_with_position: float
    coverage_2sigma: float
    flags: Counter[str]

    @property
    def worst_mm(self) -> float:
        return max(self.settled_error_mm.values())


def run(*, errors: dict[str, SensorError] | None = None, physics: Physics = IDEAL,
        resolution: int = 64, radius_mm: float = 50.0, header_radius_mm: float = 50.0,
        extra: Sequence[SimTarget] = (), spots: Sequence[tuple[str, tuple[float, float]]]
        = SPOTS, hold_s: float = HOLD_S, seed: int = 1,
        learner: LearnerConfig | None = None) -> Outcome:
    segments = [Segment(0.0, EMPTY_S, None, None)]
    t = EMPTY_S
    for label, xy in spots:
        segments.append(Segment(t, t + hold_s, label, xy))
        t += hold_s
    target = SimTarget(Schedule(tuple(segments)), radius_mm=radius_mm)
    scene = Scene.paper_rig(targets=[target, *extra], sensor_errors=errors or {},
                            physics=physics, seed=seed)
    rig = Rig.paper(resolution=resolution, target_radius_mm=header_radius_mm)
    pipe = Pipeline(rig, learner_config=learner)
    errs: dict[str, list[tuple[float, float]]] = {}
    sigmas_ok: list[bool] = []
    n_truth = n_valid = n_empty = n_fp = 0
    flags: Counter[str] = Counter()
    for k in range(int(t * HZ)):
        now = k / HZ
        frames = {s: scene.measure(s, resolution, now, seq=k) for s in ("left", "right")}
        result = pipe.process(frames, now)
        flags.update(result.flags)
        truth = scene.truth(now)
        if truth is None or truth[0] is None:
            n_empty += 1
            n_fp += int(result.valid)
            continue
        n_truth += 1
        if result.valid and result.x_mm is not None and result.y_mm is not None:
            n_valid += 1
            e = math.hypot(result.x_mm - truth[1], result.y_mm - truth[2])
            errs.setdefault(truth[0], []).append((now, e))
            if result.sigma_mm is not None:
                sigmas_ok.append(e <= 2.0 * result.sigma_mm)
    settled = {}
    for label, rows in errs.items():
        half = rows[len(rows) // 2:]
        settled[label] = float(np.mean([e for _, e in half]))
    learned = pipe.learned_rig
    assert learned is not None
    return Outcome(learned, learned.messages(pipe.rig), settled, n_valid / max(n_truth, 1),
                   n_fp / max(n_empty, 1), float(np.mean(sigmas_ok)) if sigmas_ok else 0.0,
                   flags)


def test_nominal_rig_is_left_as_the_header_says() -> None:
    out = run()
    assert out.worst_mm < 12.0, out.settled_error_mm
    assert not [m for m in out.messages if "mounted" in m or "rolled" in m or "radial" in m]
    for s in out.learned.sensors.values():
        assert s.layout.orientation == "upright"
        assert abs(s.excess_mm) < 10.0 and abs(s.yaw_offset_deg) < 1.0
    assert out.valid_fraction >= 0.97 and out.empty_with_position == 0.0


def test_upside_down_sensor_is_found_and_named() -> None:
    out = run(errors={"right": SensorError(roll_deg=180.0)})
    assert out.learned.sensors["right"].layout.orientation == "upside_down"
    assert out.learned.sensors["left"].layout.orientation == "upright"
    said = [m for m in out.messages if m.startswith("sensor right looks mounted upside down")]
    assert said and "set roll_deg = 180" in said[0] and "better" in said[0]
    assert out.worst_mm < 10.0, out.settled_error_mm
    assert out.empty_with_position == 0.0


def test_mirrored_sensor_gets_its_columns_reversed() -> None:
    # A mirrored image and an upside-down sensor look alike to a vertical target: either
    # way the columns must run reversed, and the positions must be right.
    out = run(errors={"left": SensorError(mirrored=True)})
    assert out.learned.sensors["left"].layout.columns_reversed
    assert not out.learned.sensors["right"].layout.columns_reversed
    assert any(m.startswith("sensor left looks mounted") for m in out.messages)
    assert out.worst_mm < 10.0, out.settled_error_mm
    assert out.empty_with_position == 0.0


def test_sensor_rolled_45_degrees_is_found() -> None:
    out = run(errors={"right": SensorError(roll_deg=45.0)})
    assert out.learned.sensors["right"].roll_deg == pytest.approx(45.0)
    assert any("rolled by +45 deg" in m and "set roll_deg = 45" in m for m in out.messages)
    assert out.worst_mm < 22.0, out.settled_error_mm


def _zone_directions(layout: ZoneLayout, roll_deg: float) -> np.ndarray:
    """Each chip zone's centre ray (forward, left, up) of a level sensor with this layout
    and roll."""
    az, el, _half = layout.angles_deg(64)
    rays = local_axial_rays(az, el)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    return rays @ rotation_matrix(0.0, 0.0, roll_deg).T


@pytest.mark.parametrize("mirrored", [False, True])
def test_rolled_sensor_is_told_mirrored_or_turned(mirrored: bool) -> None:
    # Rolled by 135 deg, a vertical target shows as the same diagonal band in a mirrored
    # chip as in a turned one: the floor at the band's ends says which way is up, the
    # two sensors' agreement which way is left, and together the zone rays are right.
    out = run(errors={"right": SensorError(roll_deg=135.0, mirrored=mirrored)})
    s = out.learned.sensors["right"]
    assert (s.layout.rows_reversed != s.layout.columns_reversed) == mirrored
    truth = _zone_directions(ZoneLayout(columns_reversed=mirrored), 135.0)
    learned = _zone_directions(s.layout, s.roll_deg)
    worst = np.degrees(np.arccos(np.clip(np.sum(truth * learned, axis=1), -1.0, 1.0))).max()
    assert worst < 1.0
    said = [m for m in out.messages if m.startswith("sensor right looks rolled")]
    assert said and ("mirrored = true" in said[0]) == mirrored
    # (a mirrored sensor's columns are found during the first spot)
    assert max(out.settled_error_mm["B"], out.settled_error_mm["C"]) < 25.0, \
        out.settled_error_mm
    assert out.valid_fraction > 0.9  # (0.70 when the mirrored one was taken as turned)


def test_radial_distances_are_recognised() -> None:
    out = run(physics=IDEAL.replace(distance_model="radial"))
    assert out.learned.convention_mix == pytest.approx(1.0, abs=0.25)
    assert out.learned.distance_model(Rig.paper()) == "radial"
    assert any('set distance_model = "radial"' in m for m in out.messages)
    assert out.worst_mm < 16.0, out.settled_error_mm


def test_range_excess_of_the_target_material_is_learned() -> None:
    # The chip reads the foam 50 mm beyond its surface (the paper's Table 2 implies 25-65):
    # the effective radius is about 0, and best must find it without any known spot.
    out = run(physics=IDEAL.replace(target_excess_mm=50.0))
    for s in out.learned.sensors.values():
        assert s.excess_mm == pytest.approx(50.0, abs=10.0)
    assert any("beyond its near surface" in m for m in out.messages)
    assert out.worst_mm < 12.0, out.settled_error_mm


def test_target_thinner_than_configured() -> None:
    # The header says 50 mm, the target is 35 mm: the readings lie 15 mm beyond where a
    # 50 mm cylinder's surface would be; the learner carries it as an excess (somewhat
    # more: the narrower silhouette also fits a more distant 50 mm cylinder).
    out = run(radius_mm=35.0)
    for s in out.learned.sensors.values():
        assert 8.0 < s.excess_mm < 35.0
    assert out.worst_mm < 18.0, out.settled_error_mm


def test_yaw_errors_stay_within_the_reported_sigma() -> None:
    # One target tells a sensor's yaw only to about a degree, so the positions carry the
    # rest; the sigma must say so.
    out = run(errors={"left": SensorError(yaw_deg=2.5), "right": SensorError(yaw_deg=-2.0)})
    assert out.learned.sensors["left"].yaw_offset_deg > 1.0
    assert out.learned.sensors["right"].yaw_offset_deg < -1.0
    assert out.worst_mm < 35.0, out.settled_error_mm
    assert out.coverage_2sigma >= 0.9


def test_pitched_sensors() -> None:
    out = run(errors={"left": SensorError(pitch_deg=3.0), "right": SensorError(pitch_deg=-2.5)})
    assert out.learned.sensors["left"].pitch_deg > 1.5
    assert out.learned.sensors["right"].pitch_deg < -1.0
    assert out.worst_mm < 12.0, out.settled_error_mm
    assert out.coverage_2sigma >= 0.9


def test_noise_above_the_reported_sigma_is_measured() -> None:
    out = run(errors={s: SensorError(noise_scale=2.0) for s in ("left", "right")})
    for s in out.learned.sensors.values():
        assert 1.5 <= s.noise_factor <= 3.0
    assert any("scatter" in m for m in out.messages)
    assert out.coverage_2sigma >= 0.9
    assert out.worst_mm < 19.0, out.settled_error_mm


def test_per_zone_bias_and_field_of_view_are_absorbed_honestly() -> None:
    # Neither is modelled: the positions stay usable and the sigma covers the error.
    out = run(errors={"left": SensorError(zone_bias_mm=5.0, fov_deg=62.5, zone_bias_seed=3),
                      "right": SensorError(zone_bias_mm=5.0, fov_deg=58.0, zone_bias_seed=4)})
    assert out.worst_mm < 14.0, out.settled_error_mm
    assert out.coverage_2sigma >= 0.9


def test_second_target_is_flagged_not_averaged_into_a_phantom() -> None:
    # A second cylinder stands still at (300, 750) all along (it becomes part of the
    # background at first; once the first target stands elsewhere both are in view). The
    # reported positions must be on the labelled target, never halfway between the two.
    other = SimTarget(Still(300.0, 780.0, None))
    out = run(extra=[other], spots=(("A", (700.0, 400.0)), ("C", (650.0, 720.0))))
    assert out.worst_mm < 15.0, out.settled_error_mm


def test_second_target_arriving_later_is_flagged() -> None:
    second = SimTarget(Schedule((Segment(0.0, 4.0, None, None),
                                 Segment(4.0, 1e6, None, (250.0, 700.0)))))
    out = run(extra=[second], spots=(("A", (700.0, 400.0)),), hold_s=8.0)
    assert out.flags["multiple_targets"] >= 20
    assert out.settled_error_mm["A"] < 12.0


def test_person_beyond_the_open_side_is_not_tracked() -> None:
    # Someone standing 300 mm beyond the open side is in view of both sensors but not in
    # the tracked area: no position while the frame is empty, the target tracked after.
    outsider = SimTarget(Still(470.0, 1300.0, None), radius_mm=150.0, reflectance=0.4)
    out = run(extra=[outsider])
    assert out.empty_with_position == 0.0
    assert out.worst_mm < 14.0, out.settled_error_mm


def test_4x4_learns_too_but_slower() -> None:
    # At 4x4 a zone or two per row sees the target: the first guess of the excess stays
    # at the header's unless clearly better, so the first spot is off; once learned the
    # later spots are right.
    out = run(resolution=16, errors={"right": SensorError(roll_deg=180.0)},
              physics=IDEAL.replace(target_excess_mm=40.0))
    assert out.learned.sensors["right"].layout.columns_reversed
    for s in out.learned.sensors.values():
        assert s.excess_mm == pytest.approx(40.0, abs=12.0)
    assert max(out.settled_error_mm["B"], out.settled_error_mm["C"]) < 15.0, \
        out.settled_error_mm


def test_quality_falls_when_the_model_does_not_fit() -> None:
    # The same spot read radially by chips the header says are axial: before anything is
    # learned the residuals exceed the chips' sigma, and quality says so.
    def mean_quality(physics: Physics) -> float:
        scene = Scene.paper_rig((700.0, 400.0), physics=physics, seed=5)
        empty = Scene.paper_rig(None, physics=physics, seed=5)
        pipe = Pipeline(Rig.paper(resolution=64), learn_rig=False)
        pipe.capture_background([{s: empty.measure(s, 64, k / 15.0) for s in ("left", "right")}
                                 for k in range(10)])
        q = [pipe.process({s: scene.measure(s, 64, k / 15.0) for s in ("left", "right")},
                          k / 15.0).quality for k in range(20)]
        return float(np.mean(q[5:]))

    good = mean_quality(IDEAL)
    bad = mean_quality(IDEAL.replace(distance_model="radial"))
    assert good > 0.6 and bad < 0.5 * good


def test_refinement_over_stored_spots_finds_the_paper_rig() -> None:
    # The paper's rig as fitted to its tables (brackets rolled 135 deg, yaws -2/+2 deg,
    # module offsets -15/+15 mm, weak returns reading long): at one spot the sensors'
    # excess difference trades against their yaws, four spots tell them apart, but only
    # if what the first spots taught is still there. The online steps forget it and
    # stop about 30 mm off; the batch refinement over the stored frames gets much closer.
    errors = {"left": SensorError(yaw_deg=-2.0, range_offset_mm=-15.3, roll_deg=135.0),
              "right": SensorError(yaw_deg=2.0, range_offset_mm=15.3, roll_deg=135.0)}
    spots = (("P1", (330.0, 330.0)), ("P2", (660.0, 330.0)), ("P3", (660.0, 660.0)),
             ("P4", (330.0, 660.0)))
    kwargs = {"errors": errors, "physics": physics_preset("fitted"), "spots": spots,
              "hold_s": 8.0, "seed": 3}
    refined = run(**kwargs)  # type: ignore[arg-type]
    online = run(learner=LearnerConfig(batch_refine=False), **kwargs)  # type: ignore[arg-type]
    assert refined.settled_error_mm["P4"] < 18.0, refined.settled_error_mm
    assert refined.settled_error_mm["P4"] < 0.6 * online.settled_error_mm["P4"], \
        (refined.settled_error_mm, online.settled_error_mm)
    assert refined.valid_fraction > 0.85
