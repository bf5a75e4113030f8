"""The geometric checks of grasp points (``features/plausibility.py``) on a constructed
scene: a box on a table, ray-cast into a depth image, and grasps built on purpose."""

import numpy as np
import pytest

from drake_hiergrasp.features.plausibility import (
    object_points,
    plausibility,
    sanity_check,
)

K = np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]])
H, W = 480, 640
TILT = np.radians(45)
# Table frame T in the camera frame: x away from the camera along the table, z up.
Z_T = np.array([0.0, -np.cos(TILT), -np.sin(TILT)])
X_T = np.array([0.0, np.sin(TILT), -np.cos(TILT)]) * -1
Y_T = np.cross(Z_T, X_T)
R_CT = np.stack([X_T, Y_T, Z_T], 1)
O_T = np.array([0.0, 0.0, 0.7])  # the table point on the optical axis
HALF = np.array([0.03, 0.05, 0.075])  # box half sizes along x_T (depth), y_T, z_T
C_BOX = O_T + R_CT @ np.array([0.0, 0.0, HALF[2]])


def _scene():
    cols, rows = np.meshgrid(np.arange(W), np.arange(H))
    d = np.stack([(cols - K[0, 2]) / K[0, 0], (rows - K[1, 2]) / K[1, 1], np.ones((H, W))], -1)
    # The table plane: n.p + c = 0 with n = Z_T.
    c = -Z_T @ O_T
    t_plane = -c / (d @ Z_T)
    # The box: slabs in the box frame (axes of T, centre C_BOX).
    o = -C_BOX @ R_CT  # camera origin in box coordinates
    db = d @ R_CT
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-HALF - o) / db
        t2 = (HALF - o) / db
    tn = np.minimum(t1, t2).max(-1)
    tf = np.maximum(t1, t2).min(-1)
    hit = (tn <= tf) & (tn > 0)
    t = np.where(hit, tn, t_plane)
    depth = (t * d[..., 2]).astype(np.float32)
    mask = hit
    plane = np.array([*Z_T, c])
    return depth, mask, plane


@pytest.fixture(scope="module")
def scene():
    return _scene()


def _box_point(x, y, z):
    """A point given in the box's own frame (metres from its centre along x_T, y_T, z_T)."""
    return C_BOX + R_CT @ np.array([x, y, z])


def _grasp(scene):
    # Thumb on the front face (toward the camera: -x_T), index on the back face, 3 cm
    # from the left edge, at 60 % height; the hand beside the box's left face.
    zc = 0.6 * 2 * HALF[2] - HALF[2]
    y = -(HALF[1] - 0.03)
    return {
        "thumb_tip": _box_point(-HALF[0] - 0.002, y, zc),
        "index_tip": _box_point(HALF[0] + 0.002, y, zc),
        "hand_frame": _box_point(0.0, -HALF[1] - 0.06, zc),
    }


def test_the_constructed_scene_is_a_box_on_a_table(scene):
    depth, mask, plane = scene
    assert 0.02 < mask.mean() < 0.3
    pts = object_points(depth, K, mask)
    h = pts @ plane[:3] + plane[3]
    assert h.min() > -1e-6 and abs(h.max() - 2 * HALF[2]) < 0.005


def test_a_grasp_across_the_box_is_plausible(scene):
    depth, mask, plane = scene
    g = _grasp(scene)
    v = plausibility(g, depth, K, mask, plane)
    assert v.plausible, v.reasons
    assert v.through_object and v.hand_outside
    # The index tip is behind the box, on its unseen back face; the thumb is on the front.
    assert v.tip_surface_cm["thumb_tip"] < 1.0 and v.tip_hidden["index_tip"]
    pts = object_points(depth, K, mask)
    assert sanity_check(g, plane, pts, view=(depth, K, mask)) is None
    # Without the view, the hidden index tip is only 6 cm from the nearest seen point.
    assert "index tip is 6.0 cm" in sanity_check(g, plane, pts)


def test_tips_on_one_face_are_not_plausible(scene):
    depth, mask, plane = scene
    g = _grasp(scene)
    g["index_tip"] = g["thumb_tip"] + R_CT @ np.array([0.0, 0.04, 0.0])  # both on the front
    v = plausibility(g, depth, K, mask, plane)
    assert not v.plausible
    assert any("does not pass through the object" in r for r in v.reasons)


def test_a_tip_under_the_table_is_no_grasp(scene):
    depth, mask, plane = scene
    g = _grasp(scene)
    g["thumb_tip"] = O_T + R_CT @ np.array([-0.05, 0.0, -0.02])  # 2 cm under the table
    reason = sanity_check(g, plane, object_points(depth, K, mask))
    assert reason is not None and "below the table" in reason and "2.0 cm" in reason
    v = plausibility(g, depth, K, mask, plane)
    assert not v.plausible and any("below the table" in r for r in v.reasons)


def test_a_tip_far_from_the_object_is_no_grasp(scene):
    depth, mask, plane = scene
    g = _grasp(scene)
    g["index_tip"] = _box_point(0.0, 0.25, 0.0)  # 20 cm beside the box, above the table
    reason = sanity_check(g, plane, object_points(depth, K, mask))
    assert reason is not None and "index tip" in reason and "nearest object point" in reason


def test_a_hand_inside_the_object_is_not_plausible(scene):
    depth, mask, plane = scene
    g = _grasp(scene)
    g["hand_frame"] = C_BOX
    v = plausibility(g, depth, K, mask, plane)
    assert not v.plausible and "the hand frame is inside the object" in v.reasons


def test_object_points_are_every_valid_masked_pixel_in_image_order_evenly_subsampled():
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.4, 1.2, (H, W))
    depth[rng.uniform(size=(H, W)) < 0.1] = np.nan
    depth[rng.uniform(size=(H, W)) < 0.05] = 0.0
    mask = np.zeros((H, W), bool)
    mask[100:300, 200:260] = rng.uniform(size=(200, 60)) < 0.7
    mask[350, 10] = True  # a far pixel widens the mask's bounds
    rows, cols = np.nonzero(mask & np.isfinite(depth) & (depth > 0))
    z = depth[rows, cols]
    full = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z], 1)
    np.testing.assert_array_equal(object_points(depth, K, mask), full)
    keep = np.linspace(0, len(full) - 1, 500).astype(int)
    np.testing.assert_array_equal(object_points(depth, K, mask, limit=500), full[keep])
    assert object_points(depth, K, np.zeros((H, W), bool)).shape == (0, 3)
