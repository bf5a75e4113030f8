import numpy as np
import pytest

from drake_hiergrasp.geometry import convex_hull, mask_bounds


def _area(poly):
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def test_the_hull_of_a_square_with_points_inside_and_on_its_edges_is_its_corners_ccw():
    rng = np.random.default_rng(1)
    square = np.array([[0, 0], [2, 0], [2, 1], [0, 1]], float)
    inside = rng.uniform([0.1, 0.1], [1.9, 0.9], (100, 2))
    on_edges = np.array([[1, 0], [2, 0.5], [1, 1], [0, 0.5]], float)
    hull = convex_hull(np.concatenate([inside, on_edges, square, square]))
    np.testing.assert_array_equal(hull, square)  # from the lowest-leftmost, counter-clockwise
    assert _area(hull) == pytest.approx(2.0)


def test_the_hull_holds_every_point_and_is_counter_clockwise():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(500, 2))
    hull = convex_hull(pts)
    assert _area(hull) > 0
    e = np.roll(hull, -1, axis=0) - hull
    # Every point is on the left of (or on) every edge.
    side = e[:, None, 0] * (pts[None, :, 1] - hull[:, None, 1]) - e[:, None, 1] * (
        pts[None, :, 0] - hull[:, None, 0]
    )
    assert side.min() > -1e-12


def test_fewer_than_three_distinct_points_come_back_sorted():
    assert convex_hull(np.array([[1.0, 2.0], [0.0, 0.0], [1.0, 2.0]])).tolist() == [
        [0.0, 0.0],
        [1.0, 2.0],
    ]
    assert convex_hull(np.zeros((0, 2))).shape == (0, 2)


def test_mask_bounds_are_the_half_open_rows_and_columns_of_the_pixels():
    m = np.zeros((6, 8), bool)
    assert mask_bounds(m) == (0, 0, 0, 0)
    m[2, 3] = m[4, 6] = True
    assert mask_bounds(m) == (2, 5, 3, 7)
    rows, cols = np.nonzero(m)
    r0, r1, c0, c1 = mask_bounds(m)
    assert (r0, r1 - 1, c0, c1 - 1) == (rows.min(), rows.max(), cols.min(), cols.max())
