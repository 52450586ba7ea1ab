"""``paper-program``: the paper's published program, quirk by quirk, on hand-made frames."""

from __future__ import annotations

import numpy as np
import pytest

from tests.tracking.conftest import hand_frame
from tracking.frames import TargetStatus, ZoneFrame
from tracking.geometry import Rig
from tracking.paper_program import (
    ANTI_DIAGONAL,
    PaperProgram,
    rebin_to_4x4,
    triangulate,
    triangulate_many,
)
from tracking.pipeline import Pipeline

RIG = Rig.paper()


def test_anti_diagonal_minimum_law_of_cosines_and_truncation() -> None:
    # Sensor one: anti-diagonal zones 12, 9, 6, 3 read 700, 500, 650, 900 -> A = 500. Zone 5
    # (not on the anti-diagonal) reads 200 and must be ignored. Sensor two: zones 9, 6, 3
    # read 800, 600, 610 -> B = 600 (its zone 12 is never read: 100 there changes nothing).
    # C = 940: cos = (500^2 + 940^2 - 600^2) / (2 * 500 * 940) = 773600 / 940000 = 0.822979,
    # x = 500 * 0.822979 = 411.49 -> 411, y = 500 * sqrt(1 - 0.822979^2) = 284.04 -> 284.
    one = hand_frame("left", {12: 700.0, 9: 500.0, 6: 650.0, 3: 900.0, 5: 200.0})
    two = hand_frame("right", {12: 100.0, 9: 800.0, 6: 600.0, 3: 610.0, 0: 150.0})
    result = PaperProgram(RIG).estimate({"left": one, "right": two}, 2.0)
    assert result.valid and result.estimator == "paper-program" and result.flags == ()
    assert (result.x_mm, result.y_mm) == (411.0, 284.0)
    reasons = result.zones["left"].reasons
    assert [k for k, r in enumerate(reasons) if r == "used"] == sorted(ANTI_DIAGONAL)
    assert [k for k, r in enumerate(result.zones["right"].reasons) if r == "used"] == [3, 6, 9]


def test_sensor_two_takes_sensor_ones_zone_12() -> None:
    # Sensor one's zone 12 reads 500 and is its minimum (A = 500); sensor two sees 900 at
    # best, but its minimum is min(one[12], two[9], two[6], two[3]) = 500: B = A = 500.
    # cos = 940^2 / (2 * 500 * 940) = 0.94 -> x = 470, y = 500 * sqrt(1 - 0.8836) = 170.59.
    one = hand_frame("left", {12: 500.0, 9: 800.0, 6: 800.0, 3: 800.0})
    two = hand_frame("right", {9: 900.0, 6: 950.0, 3: 990.0})
    result = PaperProgram(RIG).estimate({"left": one, "right": two}, 0.0)
    assert (result.x_mm, result.y_mm) == (470.0, 170.0)


def test_status_is_ignored_and_an_empty_zone_reads_zero() -> None:
    # A status-3 zone counts like any other. Sensor two's zones 9, 6, 3 detect nothing and
    # read 0: B = 0, cos = (A^2 + C^2) / (2 A C) > 1 is clamped to 1: the target is put on
    # the baseline at (A, 0), flagged no_triangle.
    one = hand_frame("left", {12: 700.0, 9: 450.0, 6: 700.0, 3: 700.0},
                     status=int(TargetStatus.SIGMA_FAIL))
    result = PaperProgram(RIG).estimate({"left": one, "right": hand_frame("right", {})}, 0.0)
    assert result.valid and (result.x_mm, result.y_mm) == (450.0, 0.0)
    assert "no_triangle" in result.flags


def test_a_zero_on_sensor_one_would_have_crashed_the_program() -> None:
    # Zone 3 of sensor one detects nothing (distance 0): A = 0 and the program divides by 0.
    one = hand_frame("left", {12: 700.0, 9: 450.0, 6: 700.0})
    two = hand_frame("right", {9: 600.0, 6: 600.0, 3: 600.0})
    result = PaperProgram(RIG).estimate({"left": one, "right": two}, 0.0)
    assert not result.valid and result.flags == ("division_by_zero",)
    with pytest.raises(ZeroDivisionError):
        triangulate(0, 600)


def test_baseline_is_hard_coded_and_truncation_is_toward_zero() -> None:
    # The rig says 800 mm; the program uses C = 940 whatever. A = 300, B = 1100:
    # cos = (90000 + 883600 - 1210000) / 564000 = -0.419149 -> x = -125.74 -> int -> -125
    # (toward zero, not floor), y = 300 * sqrt(1 - 0.175686) = 272.38 -> 272. Sensor one's
    # zone 12 reads 2000 so that it does not become sensor two's minimum.
    rig = Rig.paper(baseline_mm=800.0)
    one = hand_frame("left", {12: 2000.0, 9: 300.0, 6: 300.0, 3: 300.0})
    two = hand_frame("right", {k: 1100.0 for k in ANTI_DIAGONAL})
    result = PaperProgram(rig).estimate({"left": one, "right": two}, 0.0)
    assert (result.x_mm, result.y_mm) == (-125.0, 272.0)


def test_sensor_two_is_read_without_a_data_ready_check() -> None:
    program = PaperProgram(RIG)
    one = hand_frame("left", {k: 500.0 for k in ANTI_DIAGONAL})
    two = hand_frame("right", {k: 600.0 for k in ANTI_DIAGONAL})
    first = program.estimate({"left": one, "right": two}, 0.0)
    # No new frame of sensor two: its buffer still holds the last one, read again.
    again = program.estimate({"left": one, "right": None}, 1 / 15)
    assert again.valid and "stale" in again.flags
    assert (again.x_mm, again.y_mm) == (first.x_mm, first.y_mm)
    # No frame of sensor one: its data-ready check fails, the loop body does not run.
    assert not program.estimate({"left": None, "right": two}, 2 / 15).valid
    # Before sensor two ever delivered, there is nothing to read.
    assert not PaperProgram(RIG).estimate({"left": one, "right": None}, 0.0).valid


def _frame_8x8(values: dict[tuple[int, int], tuple[float, float]]) -> ZoneFrame:
    """An 8x8 frame: {(row, col): (distance, signal)}; every other zone detects nothing."""
    dist, signal = np.zeros(64), np.zeros(64)
    status, nb = np.full(64, 255), np.zeros(64)
    for (row, col), (d, s) in values.items():
        k = row * 8 + col
        dist[k], signal[k], status[k], nb[k] = d, s, 5, 1
    return ZoneFrame("left", 0.0, 0, dist, status, nb, signal_per_spad=signal)


def test_8x8_blocks_merge_into_the_4x4_zone_they_cover() -> None:
    # 4x4 zone 9 (row 2, col 1) covers 8x8 rows 4-5, cols 2-3. Its sub-zones read 600 (signal
    # 3), 620 (signal 1) and 1200 (signal 5, the strongest: a board behind): the peak is the
    # strongest return and what lies within 150 mm of it, 1200 alone. Zone 6 (rows 2-3,
    # cols 4-5) reads 500 (signal 2) and 530 (signal 1) -> (1000 + 530) / 3 = 510. Zone 3
    # (rows 0-1, cols 6-7) detects nothing -> 0, like an empty 4x4 zone.
    frame = _frame_8x8({(4, 2): (600.0, 3.0), (4, 3): (620.0, 1.0), (5, 2): (1200.0, 5.0),
                        (2, 4): (500.0, 2.0), (3, 5): (530.0, 1.0)})
    merged = rebin_to_4x4(frame)
    assert merged.shape == (16,)
    assert (merged[9], merged[6], merged[3]) == (1200, 510, 0)


def test_paper_program_runs_in_the_pipeline_at_both_resolutions() -> None:
    one = hand_frame("left", {12: 700.0, 9: 500.0, 6: 650.0, 3: 900.0})
    two = hand_frame("right", {9: 800.0, 6: 600.0, 3: 610.0})
    pipe = Pipeline(RIG, estimator="paper-program")
    result = pipe.process({"left": one, "right": two}, 0.0)
    assert (result.x_mm, result.y_mm) == (411.0, 284.0)
    # The same distances as 8x8 frames (each 4x4 zone's block filled alike) give the same.
    big = {sid: _as_8x8(frame) for sid, frame in (("left", one), ("right", two))}
    pipe8 = Pipeline(Rig.paper(resolution=64), estimator="paper-program")
    result8 = pipe8.process(big, 0.0)  # type: ignore[arg-type]
    assert (result8.x_mm, result8.y_mm) == (411.0, 284.0)
    assert result8.zones["left"].reasons.count("used") == 16


def _as_8x8(frame: ZoneFrame) -> ZoneFrame:
    def up(a: np.ndarray) -> np.ndarray:
        return np.repeat(np.repeat(a.reshape(4, 4), 2, axis=0), 2, axis=1).ravel()

    return ZoneFrame(frame.sensor_id, 0.0, 0, up(frame.distance_mm), up(frame.target_status),
                     up(frame.nb_target_detected))


def test_the_array_form_computes_exactly_what_the_program_computed() -> None:
    # The estimator (and the fit in app/validation) use the array form; on 20000 random
    # distance pairs, including clamped cosines, it gives the program's integers exactly.
    rng = np.random.default_rng(13)
    a = rng.integers(1, 3000, 20000)
    b = rng.integers(0, 3000, 20000)
    xs, ys, oks, valid = triangulate_many(a, b)
    assert valid.all()
    expected = [triangulate(int(p), int(q)) for p, q in zip(a, b, strict=True)]
    assert np.array_equal(xs, [e[0] for e in expected])
    assert np.array_equal(ys, [e[1] for e in expected])
    assert np.array_equal(oks, [e[2] for e in expected])
    assert (~oks).any() and oks.any()
    _, _, _, zero = triangulate_many(np.array([0, 5]), np.array([100, 100]))
    assert zero.tolist() == [False, True]
