"""Sliding a grasp onto the observed surface (``features.contact``), on constructed views:
a box face seen head-on 1 m away, standing on a table below it."""

import numpy as np
import pytest

from drake_hiergrasp.features.contact import ContactConfig, touch_surface

K = np.array([[500.0, 0, 80], [0, 500.0, 60], [0, 0, 1]])
FACE_Z = 1.0


@pytest.fixture
def view():
    """A 160x120 depth image: a box face at z = 1 m over pixels u 60-100, v 30-90 (10 cm
    square-ish), background wall at 2 m; the table is the plane y = 0.07 m (normal -y,
    toward the camera)."""
    depth = np.full((120, 160), 2.0, np.float32)
    mask = np.zeros((120, 160), bool)
    mask[30:90, 60:100] = True
    depth[mask] = FACE_Z
    plane = np.array([0.0, -1.0, 0.0, 0.07])
    return depth, mask, plane


def _grasp(front_z: float, width: float = 0.06, x: float = 0.0):
    thumb = np.array([x, 0.0, front_z])
    index = thumb + np.array([0.0, 0.0, width])
    hand = thumb + np.array([-0.05, 0.0, width / 2])
    return {"thumb_tip": thumb, "index_tip": index, "hand_frame": hand}


@pytest.mark.parametrize("front_z", [0.97, 1.015])
def test_the_front_tip_lands_on_the_seen_surface(view, front_z):
    """3 cm in front of the face, or 1.5 cm sunk into it: the whole grasp slides along
    the thumb-index line until the thumb is on the face; width and the hand's place
    relative to the tips are kept."""
    depth, mask, plane = view
    points = _grasp(front_z)
    c = touch_surface(points, depth, K, mask, plane)
    assert c.moved
    assert c.points_C["thumb_tip"][2] == pytest.approx(FACE_Z, abs=0.003)
    assert c.shift == pytest.approx(FACE_Z - front_z, abs=0.003)
    for k in points:
        np.testing.assert_allclose(c.points_C[k] - points[k], [0, 0, c.shift], atol=1e-9)


def test_a_line_beside_the_object_or_too_far_leaves_the_grasp(view):
    depth, mask, plane = view
    beside = _grasp(0.97, x=0.2)  # projects off the mask: nothing to touch
    c = touch_surface(beside, depth, K, mask, plane)
    assert not c.moved and c.shift == 0.0
    for k in beside:
        np.testing.assert_array_equal(c.points_C[k], beside[k])
    far = _grasp(0.90)  # the face is 10 cm away, beyond max_shift
    assert not touch_surface(far, depth, K, mask, plane, ContactConfig(max_shift=0.04)).moved
    assert touch_surface(far, depth, K, mask, plane, ContactConfig(max_shift=0.12)).moved


def test_the_front_tip_is_the_one_nearer_the_camera(view):
    """With the index tip in front (the grasp reversed), it is the index that lands on
    the face."""
    depth, mask, plane = view
    g = _grasp(0.97)
    reversed_ = {
        "thumb_tip": g["index_tip"],
        "index_tip": g["thumb_tip"],
        "hand_frame": g["hand_frame"],
    }
    c = touch_surface(reversed_, depth, K, mask, plane)
    assert c.points_C["index_tip"][2] == pytest.approx(FACE_Z, abs=0.003)


def test_no_entry_below_the_table(view):
    """The same face, but the grasp line runs under the table plane: no contact there."""
    depth, mask, plane = view
    low = _grasp(0.97)
    below = np.array([0.0, -1.0, 0.0, -0.05])  # the table above the line: y < -0.05 is above
    assert not touch_surface(low, depth, K, mask, below).moved
