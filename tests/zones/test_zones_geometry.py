"""Zone polygons: validation, signed distance, the share of a disc inside, field of view."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tracking.geometry import Rig
from tracking.zones import (
    PolygonSet,
    disc_fractions,
    polygon_problem,
    polygons_overlap,
    visible_to_rig,
)

SQUARE = [(0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0)]


def test_a_square_is_a_valid_zone_in_either_direction() -> None:
    assert polygon_problem(SQUARE) is None
    assert polygon_problem(SQUARE[::-1]) is None


@pytest.mark.parametrize(("points", "message"), [
    ([(0, 0), (100, 0)], "has 2 points; a zone needs at least 3"),
    ([(0, 0), (100, 100), (100, 0), (0, 100)], "edges 1 and 3 cross"),
    ([(0, 0), (50, 50), (100, 100)], "lie on one line"),
    ([(0, 0), (100, 0), (100, 0), (0, 100)], "corners 2 and 3 are the same point"),
    ([(0, 0), (100, 0), (math.nan, 100)], "finite number"),
    ([(0, 0), (1e300, 0), (0, 1e300)], "within ±1000000 mm"),
    ([(0, 0), (100, 0), (50, 120), (100, 100), (0, 100)], "edges 2 and 4 cross"),
])
def test_bad_outlines_are_named(points: list[tuple[float, float]], message: str) -> None:
    problem = polygon_problem(points)
    assert problem is not None and message in problem


def test_signed_distance_is_negative_inside_and_euclidean_outside() -> None:
    poly = PolygonSet([np.array(SQUARE)])
    got = poly.signed_distance(np.array([[50, 50], [150, 50], [100, 50], [-30, -40],
                                         [90, 50]]))[:, 0]
    # centre 50 mm from every edge; 50 mm right of x=100; on the edge; 3-4-5 from the corner
    np.testing.assert_allclose(got, [-50, 50, 0, 50, -10], atol=1e-9)


def test_signed_distance_handles_several_polygons_including_a_concave_one() -> None:
    # an L shape: the notch at (75, 75) is outside it, 25 mm from the inner edges
    ell = np.array([(0, 0), (100, 0), (100, 50), (50, 50), (50, 100), (0, 100)], float)
    polys = PolygonSet([np.array(SQUARE), ell])
    got = polys.signed_distance(np.array([[75, 75], [25, 75]]))
    np.testing.assert_allclose(got, [[-25, 25], [-25, -25]], atol=1e-9)


@pytest.mark.parametrize("d_over_r", [-0.8, -0.4, 0.0, 0.3, 0.7, 1.2])
def test_share_of_a_disc_inside_a_half_plane_matches_the_circular_segment(
        d_over_r: float) -> None:
    # A disc of radius r whose centre is d inside a long straight edge: the part outside is
    # a circular segment of angle theta = 2 acos(d / r), area r^2 (theta - sin theta) / 2,
    # so the share inside is 1 - (theta - sin theta) / (2 pi).
    r = 40.0
    big = PolygonSet([np.array([(-1e4, -1e4), (0, -1e4), (0, 1e4), (-1e4, 1e4)])])
    inside, _ = disc_fractions(big, np.array([[-d_over_r * r, 0.0]]), np.array([r]),
                               np.array([0.0]))
    d = max(-1.0, min(1.0, d_over_r))
    theta = 2 * math.acos(d)
    expected = 1 - (theta - math.sin(theta)) / (2 * math.pi)
    assert abs(float(inside[0, 0]) - expected) <= 1.5 / 64  # 64 samples over the disc


def test_growing_a_polygon_by_the_margin_takes_in_discs_near_its_edge() -> None:
    poly = PolygonSet([np.array(SQUARE)])
    # centre 30 mm right of the edge x = 100 with sigma 10: none of the disc is in the
    # square, all of it is within a 45 mm margin (30 + 10 <= 45), a little over half within 30
    inside, grown = disc_fractions(poly, np.array([[130.0, 50.0]] * 3),
                                   np.array([10.0, 10.0, 10.0]), np.array([45.0]))
    assert inside[0, 0] == 0.0 and grown[0, 0] == 1.0
    _, at_30 = disc_fractions(poly, np.array([[130.0, 50.0]]), np.array([10.0]),
                              np.array([30.0]))
    assert 0.45 <= at_30[0, 0] <= 0.55


def test_a_point_without_sigma_is_in_or_out() -> None:
    poly = PolygonSet([np.array(SQUARE)])
    inside, _ = disc_fractions(poly, np.array([[10.0, 10.0], [110.0, 10.0]]),
                               np.array([math.nan, 0.0]), np.array([0.0]))
    assert inside[:, 0].tolist() == [1.0, 0.0]


def test_overlap_of_polygons() -> None:
    sq = np.array(SQUARE)
    assert polygons_overlap(sq, sq + 50)                 # corners inside each other
    assert not polygons_overlap(sq, sq + 150)            # apart
    cross = np.array([(-10, 40), (110, 40), (110, 60), (-10, 60)])
    assert polygons_overlap(sq, cross)                   # edges cross, no corner inside
    assert polygons_overlap(sq, sq * 0.2 + 40)           # one wholly inside the other


def test_zones_in_front_of_the_paper_rig_are_visible_and_others_not() -> None:
    rig = Rig.paper()
    assert visible_to_rig(SQUARE, rig)
    behind = [(200, -300), (700, -300), (700, -100), (200, -100)]
    assert not visible_to_rig(behind, rig)
    far = [(5000, 5000), (5100, 5000), (5100, 5100)]
    assert not visible_to_rig(far, rig)
    # Between the two fields of view, 2 m out: left sees 15-75 deg (x > 2000 / tan 75 =
    # 536 mm at y = 2000), right sees 105-165 deg from x = 940 (x < 940 - 536 = 404 mm).
    gap = [(440, 1980), (500, 1980), (500, 2020), (440, 2020)]
    assert not visible_to_rig(gap, rig)
    assert visible_to_rig([(560, 1980), (600, 1980), (600, 2020)], rig)
