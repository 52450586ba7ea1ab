"""The ``mirrored`` sensor setting: what the learner advises is exactly what it found.

The simulator renders a rig whose truth differs from its header (a mirrored chip, one
whose rows run the other way); ``best`` runs on the header alone, as ``evaluate`` does. The
learner's advice is then applied to the header (``roll_deg``, ``mirrored``) and a new
pipeline on that header must start with the zone geometry the learner had found. A mirrored
rig whose header says so must track about as well as an upright rig.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping

import numpy as np
import pytest

from drivers.sim.motion import Schedule, Segment
from drivers.sim.physics import physics_preset
from drivers.sim.scene import Scene, SensorError
from drivers.sim.targets import SimTarget
from tracking.adjustment import RigAdjustment
from tracking.calibration import choose_orientations
from tracking.geometry import Rig, SensorPose, local_axial_rays, zone_rays_world
from tracking.layout import ZoneLayout, advice, header_setting
from tracking.pipeline import Pipeline

SPOTS = (("A", (700.0, 400.0)), ("B", (280.0, 450.0)), ("C", (600.0, 800.0)))
EMPTY_S, HOLD_S, HZ, RES = 2.0, 6.0, 15.0, 64
IDEAL = physics_preset("ideal")
HEADER = Rig.paper(resolution=RES)


def header_with(rig: Rig, sensor_id: str, **changes: object) -> Rig:
    return dataclasses.replace(rig, sensors=tuple(
        dataclasses.replace(p, **changes) if p.id == sensor_id else p  # type: ignore[arg-type]
        for p in rig.sensors))


def run(header: Rig, errors: Mapping[str, SensorError], mount_height_mm: float = 500.0
        ) -> tuple[Pipeline, dict[str, float]]:
    """The pipeline after the target's three spots, and its mean error per spot over the
    second half of each (mm)."""
    segments = [Segment(0.0, EMPTY_S, None, None)]
    t = EMPTY_S
    for label, xy in SPOTS:
        segments.append(Segment(t, t + HOLD_S, label, xy))
        t += HOLD_S
    scene = Scene.paper_rig(targets=[SimTarget(Schedule(tuple(segments)))],
                            sensor_errors=dict(errors), physics=IDEAL, seed=1,
                            mount_height_mm=mount_height_mm)
    pipe = Pipeline(header)
    errs: dict[str, list[float]] = {}
    for k in range(int(t * HZ)):
        now = k / HZ
        result = pipe.process({s: scene.measure(s, RES, now, seq=k) for s in ("left", "right")},
                              now)
        truth = scene.truth(now)
        if truth is not None and result.valid and result.x_mm is not None \
                and result.y_mm is not None:
            errs.setdefault(truth[0], []).append(math.hypot(result.x_mm - truth[1],
                                                            result.y_mm - truth[2]))
    return pipe, {label: float(np.mean(v[len(v) // 2:])) for label, v in errs.items()}


def rays(pose: SensorPose, layout: ZoneLayout) -> np.ndarray:
    """World directions of a sensor's zones read through ``layout`` (as best reads them)."""
    az, el, _half = layout.angles_deg(RES)
    local = local_axial_rays(az, el)
    local /= np.linalg.norm(local, axis=-1, keepdims=True)
    return local @ pose.rotation().T


def apply_advice(rig: Rig, messages: list[str]) -> Rig:
    """The header after doing what each message says (``set roll_deg = R and mirrored =
    true``), as a user would."""
    for m in messages:
        found = re.match(r"sensor (\w+) looks", m)
        if found is None or "set " not in m:
            continue
        sid = found.group(1)
        todo = m.rsplit("set ", 1)[1]
        changes: dict[str, object] = {}
        roll = re.search(r"roll_deg = (-?[\d.]+)", todo)
        if roll:
            changes["roll_deg"] = float(roll.group(1))
        mirror = re.search(r"mirrored = (true|false)", todo)
        if mirror:
            changes["mirrored"] = mirror.group(1) == "true"
        rig = header_with(rig, sid, **changes)
    return rig


def assert_advice_reproduces(pipe: Pipeline, sensor_id: str) -> Rig:
    """Apply the learner's advice to the header: a pipeline on the new header starts with
    the zone directions the learner had found (layout and roll; yaw as the header's)."""
    learned = pipe.learned_rig
    assert learned is not None
    found = learned.sensors[sensor_id]
    old = pipe.rig.sensor(sensor_id)
    new_rig = apply_advice(pipe.rig, learned.messages(pipe.rig))
    fresh = Pipeline(new_rig)
    start = fresh._best.adjustment.of(sensor_id).layout
    new_pose = fresh._best.rig.sensor(sensor_id)
    want = rays(dataclasses.replace(old, roll_deg=old.roll_deg + found.roll_deg), found.layout)
    np.testing.assert_allclose(rays(new_pose, start), want, atol=1e-9)
    # ... and the geometry module (the 3D scene's rays) agrees with the pipeline.
    np.testing.assert_allclose(zone_rays_world(new_pose, RES), want, atol=1e-9)
    # The new header is what the learner believes: it has nothing more to say about it.
    assert fresh.learned_rig is not None and not [
        m for m in fresh.learned_rig.messages(new_rig) if m.startswith(f"sensor {sensor_id}")]
    return new_rig


def test_mirrored_pose_geometry_is_the_column_reversed_layout() -> None:
    pose = SensorPose("left", 0.0, 0.0, 0.0, 45.0, 3.0, 30.0)
    mirrored = dataclasses.replace(pose, mirrored=True)
    np.testing.assert_allclose(zone_rays_world(mirrored, RES),
                               rays(pose, ZoneLayout(columns_reversed=True)), atol=1e-12)
    assert not np.allclose(zone_rays_world(mirrored, RES), zone_rays_world(pose, RES))
    # Mirrored, then turned 180 deg: the rows run the other way (the flipped layout).
    turned = dataclasses.replace(mirrored, roll_deg=pose.roll_deg + 180.0)
    np.testing.assert_allclose(zone_rays_world(turned, RES),
                               rays(pose, ZoneLayout.named("flipped")), atol=1e-12)


@pytest.mark.parametrize("name", ["upright", "upside_down", "mirrored", "flipped"])
def test_header_setting_round_trips_every_layout(name: str) -> None:
    layout = ZoneLayout.named(name)
    roll, mirrored = header_setting(layout, 10.0)
    pose = SensorPose("s", yaw_deg=45.0, roll_deg=10.0)
    as_set = dataclasses.replace(pose, roll_deg=roll, mirrored=mirrored)
    np.testing.assert_allclose(zone_rays_world(as_set, RES), rays(pose, layout), atol=1e-12)
    assert advice(layout, 10.0, roll, mirrored) is None
    assert advice(ZoneLayout.named("flipped"), 0.0, 0.0, False) \
        == "set roll_deg = 180 and mirrored = true"


def test_pipeline_starts_a_mirrored_header_with_its_columns_reversed() -> None:
    rig = header_with(HEADER, "left", mirrored=True)
    pipe = Pipeline(rig)
    assert pipe._best.adjustment.of("left").layout == ZoneLayout(columns_reversed=True)
    assert pipe._best.adjustment.of("right").layout.is_identity
    assert pipe.learned_rig is not None
    assert pipe.learned_rig.sensors["left"].layout.orientation == "mirrored"
    assert pipe.learned_rig.messages(rig) == []
    # A calibration's orientation is absolute and stands as it is.
    from tracking.calibration import Calibration, SensorCorrection
    cal = Calibration({"left": SensorCorrection(orientation="upside_down"),
                       "right": SensorCorrection()})
    with_cal = Pipeline(rig, calibration=cal)
    assert with_cal._best.adjustment.of("left").layout.orientation == "upside_down"
    assert with_cal._best.adjustment.of("right").layout.orientation == "upright"
    assert isinstance(with_cal._best.adjustment, RigAdjustment)


@pytest.mark.parametrize(("error", "mount_height_mm", "orientation", "advice", "roll_deg"), [
    # A mirrored image: the columns alone.
    (SensorError(mirrored=True), 500.0, "mirrored", ": set mirrored = true", 0.0),
    # Rows reversed (a mirror turned 180 deg): the floor, 400 mm below, shows in the top
    # rows, the target decides the columns. Advice: roll 180 AND mirrored.
    (SensorError(mirrored=True, roll_deg=180.0), 400.0, "flipped",
     "set roll_deg = 180 and mirrored = true", 180.0),
])
def test_upright_header_advice_for_a_mirrored_truth_is_exact(
        error: SensorError, mount_height_mm: float, orientation: str, advice: str,
        roll_deg: float) -> None:
    pipe, errors = run(HEADER, {"left": error}, mount_height_mm=mount_height_mm)
    assert pipe.learned_rig is not None
    assert pipe.learned_rig.sensors["left"].layout.orientation == orientation
    messages = pipe.learned_rig.messages(pipe.rig)
    said = [m for m in messages if m.startswith(f"sensor left looks mounted {orientation}")]
    assert said and said[0].endswith(advice), messages
    assert max(errors.values()) < 12.0, errors
    new = assert_advice_reproduces(pipe, "left")
    assert new.sensor("left").mirrored and new.sensor("left").roll_deg == roll_deg


def test_mirrored_rig_with_mirrored_header_tracks_like_an_upright_rig() -> None:
    _upright, upright_errors = run(HEADER, {})
    mirrored, mirrored_errors = run(header_with(HEADER, "left", mirrored=True),
                                    {"left": SensorError(mirrored=True)})
    assert mirrored.learned_rig is not None
    assert mirrored.learned_rig.sensors["left"].layout.orientation == "mirrored"
    assert mirrored.learned_rig.messages(mirrored.rig) == []
    assert max(mirrored_errors.values()) < 12.0, mirrored_errors
    assert np.mean(list(mirrored_errors.values())) \
        <= np.mean(list(upright_errors.values())) + 3.0, (mirrored_errors, upright_errors)


def test_rolled_45_and_mirrored_rig_with_its_header_is_left_alone() -> None:
    # The learner sees the target's diagonal band in the chip's grid; the header's mirror
    # stays (a rolled sensor is turned, not mirrored beyond what the header says).
    header = header_with(HEADER, "right", mirrored=True, roll_deg=45.0)
    pipe, errors = run(header, {"right": SensorError(mirrored=True, roll_deg=45.0)})
    assert pipe.learned_rig is not None
    right = pipe.learned_rig.sensors["right"]
    assert right.layout.orientation == "mirrored" and right.roll_deg == 0.0
    assert not [m for m in pipe.learned_rig.messages(header) if "right" in m]
    assert max(errors.values()) < 25.0, errors


def test_calibration_orientation_is_absolute_and_prefers_the_headers_mirror() -> None:
    from tracking.background import BackgroundModel

    errors = {"left": SensorError(mirrored=True)}
    empty = Scene.paper_rig(None, noise=False, sensor_errors=errors, physics="ideal")
    background = BackgroundModel()
    background.capture([{s: empty.measure(s, RES, 0.0) for s in ("left", "right")}])
    frames, truth = [], []
    for xy in ((700.0, 400.0), (280.0, 450.0), (600.0, 800.0), (330.0, 660.0)):
        scene = Scene.paper_rig(xy, noise=False, sensor_errors=errors, physics="ideal")
        for s in ("left", "right"):
            frames.append(scene.measure(s, RES, 0.0))
            truth.append(xy)
    plain = choose_orientations(HEADER, frames, truth, background)
    told = choose_orientations(header_with(HEADER, "left", mirrored=True), frames, truth,
                               background)
    # The same chip, the same absolute answer's columns: reversed for left either way.
    assert ZoneLayout.named(plain.orientations["left"]).columns_reversed
    assert told.orientations == {"left": "mirrored", "right": "upright"}
    assert told.ratio["left"] > 3.0


def test_simulator_renders_a_mirrored_nominal_pose_mirrored() -> None:
    hidden = Scene.paper_rig((700.0, 400.0), noise=False, physics="ideal",
                             sensor_errors={"left": SensorError(mirrored=True)})
    base = Scene.paper_rig((700.0, 400.0), noise=False, physics="ideal")
    stated = dataclasses.replace(base, rig=header_with(base.rig, "left", mirrored=True),
                                 _cache={})
    a, b = hidden.measure("left", RES, 0.0), stated.measure("left", RES, 0.0)
    np.testing.assert_array_equal(a.distance_mm, b.distance_mm)
    assert not np.array_equal(a.distance_mm, base.measure("left", RES, 0.0).distance_mm)


@pytest.mark.parametrize("mirrored", [False, True])
def test_following_the_advice_for_a_rolled_sensor_leaves_nothing_to_say(mirrored: bool) -> None:
    # The paper's brackets roll the sensors by 135 deg. The learner finds it (and a mirror)
    # from an upright header; a user sets what it says; on the next start the learner
    # must read its tests (floor along the band, which way is left) through the header's
    # roll and mirror, leave them alone, and track as well. (Before, the floor test took the
    # chip's grid for upright: with roll_deg = 135 in the header it turned left and right
    # round and tracking went 30-60 mm off.)
    errors = {"right": SensorError(roll_deg=135.0, mirrored=mirrored)}
    pipe, _first = run(HEADER, errors)
    new_header = assert_advice_reproduces(pipe, "right")
    assert new_header.sensor("right").mirrored == mirrored
    assert new_header.sensor("right").roll_deg == pytest.approx(135.0)
    again, errors_after = run(new_header, {"right": SensorError(roll_deg=135.0,
                                                                mirrored=mirrored)})
    assert again.learned_rig is not None
    right = again.learned_rig.sensors["right"]
    assert right.roll_deg == 0.0
    assert right.layout.columns_reversed == mirrored and not right.layout.rows_reversed
    assert not [m for m in again.learned_rig.messages(new_header) if "right" in m]
    assert max(errors_after.values()) < 15.0, errors_after


def test_a_header_that_says_upside_down_is_believed_when_the_floor_shows() -> None:
    # roll_deg = 180 in the header and the sensor really upside down, the floor 400 mm below
    # in view: the rows test must read "top" as what the header's roll makes top. (Read as
    # chip rows, it called the sensor flipped, advised "roll_deg = 0 and mirrored = true"
    # and tracked 24 mm off.)
    header = header_with(HEADER, "left", roll_deg=180.0)
    pipe, errors = run(header, {"left": SensorError(roll_deg=180.0)}, mount_height_mm=400.0)
    assert pipe.learned_rig is not None
    assert pipe.learned_rig.sensors["left"].layout.orientation == "upright"
    assert not [m for m in pipe.learned_rig.messages(header) if "left" in m]
    assert max(errors.values()) < 12.0, errors
