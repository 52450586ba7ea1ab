"""The rig learner's frame store keeps frames spread over the places the target was."""

from __future__ import annotations

import math

import pytest

from tracking.frame_reservoir import FrameReservoir


def test_a_long_stay_at_one_spot_does_not_push_out_the_others() -> None:
    store = FrameReservoir(capacity=12, per_cell=8, cell_mm=100.0)
    for k in range(4):
        store.add({"left": None, "right": None, "k": None}, 150.0 + k, 150.0)
    for k in range(50):  # minutes at another spot
        store.add({"left": None}, 650.0 + (k % 3), 650.0)
    assert len(store) == 12
    assert store.places == 2
    kept = [len(f) for f in store]
    assert kept.count(3) == 4  # all four frames of the first spot are still there
    assert kept.count(1) == 8  # the crowded spot keeps its newest per_cell


def test_new_place_and_spread() -> None:
    store = FrameReservoir(capacity=10, per_cell=5, cell_mm=120.0)
    assert store.add({}, 10.0, 10.0) is True
    assert store.add({}, 20.0, 30.0) is False  # same cell
    assert store.spread_mm == 0.0
    assert store.add({}, 370.0, 10.0) is True
    assert store.spread_mm == pytest.approx(360.0)
    assert store.add({}, math.nan, 5.0) is False
    assert store.added == 3 and len(store) == 3


def test_bad_sizes_are_refused() -> None:
    with pytest.raises(ValueError, match="capacity"):
        FrameReservoir(capacity=0)
