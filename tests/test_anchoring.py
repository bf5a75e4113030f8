"""features.anchoring: grasp points moved onto the object's observed extent, on constructed
boxes and cylinders (the table is z = 0, the camera far along -x, up +z)."""

import dataclasses

import numpy as np
import pytest

from drake_hiergrasp.features.anchoring import (
    AnchorConfig,
    Anchors,
    _Extent,
    anchor_grasp,
    depth_parts,
    footprint_sides,
    footprint_size,
    learn_anchors,
)

PLANE = np.array([0.0, 0.0, 1.0, 0.0])
UP = np.array([0.0, 0.0, 1.0])
RNG = np.random.default_rng(3)


def _rot(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def box(width: float, depth: float, height: float, yaw: float = 0.0, c=(0.6, 0.1)):
    """The seen points of a box (its top and the face toward the camera) and the grasp
    rule's points: tips on the front and back faces 3 cm from the left (+y) edge at 0.6 of
    the height, the hand 6 cm beyond the left face."""
    R, o = _rot(yaw), np.array([c[0], c[1], 0.0])
    n = 3000
    top = np.stack(
        [
            RNG.uniform(-depth / 2, depth / 2, n),
            RNG.uniform(-width / 2, width / 2, n),
            np.full(n, height),
        ],
        1,
    )
    front = np.stack(
        [np.full(n, -depth / 2), RNG.uniform(-width / 2, width / 2, n), RNG.uniform(0, height, n)],
        1,
    )
    P = np.concatenate([top, front]) @ R.T + o
    y = width / 2 - 0.03
    z = 0.6 * height
    local = {
        "thumb_tip": np.array([-depth / 2, y, z]),
        "index_tip": np.array([depth / 2, y, z]),
        "hand_frame": np.array([0.0, width / 2 + 0.06, 0.7 * height]),
    }
    return extent(P), {k: R @ v + o for k, v in local.items()}


def cylinder(radius: float, height: float, c=(0.6, -0.1), rng=RNG):
    """The seen points of a standing cylinder (its top disc and the half toward the camera)
    and an enveloping grasp from its right (-y) side, the tips closing along +x."""
    o = np.array([c[0], c[1], 0.0])
    n = 3000
    facing = np.arctan2(-c[1], -c[0])  # toward the camera, at the origin
    a = rng.uniform(facing - np.pi / 2, facing + np.pi / 2, n)
    side = np.stack([radius * np.cos(a), radius * np.sin(a), rng.uniform(0, height, n)], 1)
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    b = rng.uniform(0, 2 * np.pi, n)
    disc = np.stack([r * np.cos(b), r * np.sin(b), np.full(n, height)], 1)
    P = np.concatenate([side, disc]) + o
    w = np.radians(105)
    z = 0.55 * height
    right, toward = np.array([0.0, -1.0, 0.0]), np.array([-1.0, 0.0, 0.0])
    points = {
        "thumb_tip": o + radius * (np.cos(w) * right + np.sin(w) * toward) + [0, 0, z],
        "index_tip": o + radius * (np.cos(w) * right - np.sin(w) * toward) + [0, 0, z],
        "hand_frame": o + (radius + 0.05) * right + [0, 0, z],
    }
    return extent(P), points


def extent(P: np.ndarray) -> _Extent:
    return _Extent(P, P[:, 2].copy(), UP, PLANE)


BOXES = [
    box(0.07, 0.05, 0.12, 0.0),
    box(0.10, 0.06, 0.15, 0.3),
    box(0.13, 0.07, 0.10, -0.2),
    box(0.09, 0.05, 0.18, 0.1),
    box(0.12, 0.06, 0.14, -0.35),
]


def _demos(cases, noise: float = 0.003):
    """Demonstrations as solved by IK: each point within a few mm of its rule target."""
    rng = np.random.default_rng(5)
    return [
        ({k: p + rng.uniform(-noise, noise, 3) for k, p in points.items()}, ext)
        for ext, points in cases
    ]


def test_box_anchors_are_the_rule():
    a = learn_anchors(_demos(BOXES))
    assert a.snap  # box grasps lie along the footprint's sides
    anchor, offset = a.rules["thumb_tip"]["side"]
    assert anchor == "far" and offset == pytest.approx(-0.03, abs=0.004)
    assert a.rules["thumb_tip"]["grasp"][0] == "near"
    assert a.rules["index_tip"]["grasp"][0] == "far"
    assert a.rules["thumb_tip"]["up"] == ("fraction", pytest.approx(0.6, abs=0.02))
    assert max(a.spread["thumb_tip"].values()) < 0.005


def test_a_wider_box_is_grasped_by_its_edge():
    """Voted points a few cm off along the face (what a feature at mid-face gives on a box
    wider than the training ones) and turned by 4 deg land on the rule's points."""
    a = learn_anchors(_demos(BOXES))
    ext, truth = box(0.16, 0.08, 0.13, 0.5)
    R = _rot(np.radians(4))
    centre = (truth["thumb_tip"] + truth["index_tip"]) / 2
    off = np.array([0.01, 0.025, -0.012])
    voted = {k: R @ (p - centre) + centre + off for k, p in truth.items()}
    out = anchor_grasp(voted, ext, a)
    assert out.moved
    for k in ("thumb_tip", "index_tip"):
        before = np.linalg.norm(voted[k] - truth[k])
        after = np.linalg.norm(out.points_C[k] - truth[k])
        assert before > 0.025 and after < 0.006, (k, before, after)
    assert np.linalg.norm(out.points_C["hand_frame"] - truth["hand_frame"]) < 0.01
    assert np.allclose(out.shift_C["thumb_tip"], out.points_C["thumb_tip"] - voted["thumb_tip"])


def test_far_anchor_is_left_alone_and_near_one_taken_whole():
    """An anchor more than twice ``max_shift`` away is taken for another object's (the vote
    stands); within ``max_shift`` the point goes all the way."""
    a = learn_anchors(_demos(BOXES))
    ext, truth = box(0.10, 0.06, 0.12, 0.0)
    cfg = a.config
    side = np.array([0.0, 1.0, 0.0])
    far = {k: p + 2.5 * cfg.max_shift * side for k, p in truth.items()}
    out = anchor_grasp(far, ext, a)
    for k in ("thumb_tip", "index_tip"):  # along the side: not moved
        assert out.points_C[k][1] == pytest.approx(far[k][1], abs=1e-9)
    near = {k: p + 0.8 * cfg.max_shift * side for k, p in truth.items()}
    out = anchor_grasp(near, ext, a)
    for k in ("thumb_tip", "index_tip"):
        assert out.points_C[k][1] == pytest.approx(truth[k][1], abs=0.004)


def test_a_far_anchor_of_the_only_object_takes_the_point_all_the_way():
    """With ``one_object`` (the frame's only region, or a mask target's) a point 1.5 and 2.5
    times ``max_shift`` from its anchor goes all the way to it, wherever the vote put it;
    in clutter the move fades (by half at 1.5 times, not at all at 2.5 times)."""
    a = learn_anchors(_demos(BOXES))
    ext, truth = box(0.10, 0.06, 0.12, 0.0)
    L = a.config.max_shift
    side = np.array([0.0, 1.0, 0.0])
    for k_far, fade in ((1.5, 0.5), (2.5, 0.0)):
        voted = {k: p + k_far * L * side for k, p in truth.items()}
        alone = anchor_grasp(voted, ext, a, one_object=True).points_C
        clutter = anchor_grasp(voted, ext, a).points_C
        for k in ("thumb_tip", "index_tip"):
            d = voted[k][1] - truth[k][1]  # how far the anchor is, about k_far * L
            assert alone[k][1] == pytest.approx(truth[k][1], abs=0.004)
            assert voted[k][1] - clutter[k][1] == pytest.approx(fade * d, abs=0.006)


def test_cylinders_do_not_snap_and_keep_their_centre():
    cases = [cylinder(r, h) for r, h in ((0.03, 0.10), (0.04, 0.14), (0.035, 0.12), (0.045, 0.09))]
    a = learn_anchors(_demos(cases))
    assert not a.snap
    ext, truth = cylinder(0.038, 0.11)
    voted = {k: p + np.array([-0.015, 0.012, 0.01]) for k, p in truth.items()}
    out = anchor_grasp(voted, ext, a)
    for k in ("thumb_tip", "index_tip"):
        assert np.linalg.norm(out.points_C[k] - truth[k]) < 0.006


CYLINDERS = [
    cylinder(r, h, c, np.random.default_rng(7))
    for r, h, c in (
        (0.03, 0.10, (0.6, -0.25)),
        (0.04, 0.14, (0.5, 0.2)),
        (0.035, 0.12, (0.7, 0.0)),
        (0.045, 0.09, (0.55, -0.1)),
    )
]
"""Cylinders across the view (14-27 deg apart as the camera sees them), all grasped along
the camera's x axis."""


def test_cylinder_grasp_lines_are_learned_in_the_frame_where_they_agree():
    """The cylinders' lines all lie along the camera frame's x axis; in the view frame they
    turn with the object's bearing. A voted line turned 12 deg is put back on the camera's."""
    a = learn_anchors(_demos(CYLINDERS, noise=0.001))
    assert not a.snap and a.line is not None and a.line_frame == "camera"
    assert a.line == pytest.approx((1.0, 0.0, 0.0, -1.0), abs=0.02)  # side: the hand's, -y
    ext, truth = cylinder(0.038, 0.11, (0.65, 0.15), np.random.default_rng(8))
    centre = (truth["thumb_tip"] + truth["index_tip"]) / 2
    voted = {k: _rot(np.radians(12)) @ (p - centre) + centre for k, p in truth.items()}
    out = anchor_grasp(voted, ext, a, one_object=True)
    unlearned = anchor_grasp(voted, ext, dataclasses.replace(a, line=None), one_object=True)
    for k in ("thumb_tip", "index_tip"):
        assert np.linalg.norm(out.points_C[k] - truth[k]) < 0.003
        assert np.linalg.norm(unlearned.points_C[k] - truth[k]) > 0.005


def test_no_line_is_learned_where_the_demonstrations_disagree_or_snap():
    """Boxes snap (their footprint's sides turn the line); cylinders grasped from bearings
    20 deg apart in both frames learn no line: the voted one stays."""
    assert learn_anchors(_demos(BOXES)).line is None
    turned = []
    for (ext, points), yaw in zip(CYLINDERS, np.radians([-20.0, 0.0, 20.0, 10.0])):
        o = ext.points.mean(axis=0) * [1, 1, 0]
        turned.append((ext, {k: _rot(yaw) @ (p - o) + o for k, p in points.items()}))
    assert learn_anchors(_demos(turned, noise=0.001)).line is None


def test_no_extent_or_no_line_leaves_the_vote_with_a_reason():
    a = learn_anchors(_demos(BOXES))
    ext, truth = BOXES[0]
    out = anchor_grasp(truth, None, a)
    assert not out.moved and "object points" in out.reason
    same = dict(truth, index_tip=truth["thumb_tip"].copy())
    out = anchor_grasp(same, ext, a)
    assert not out.moved and "thumb-index line" in out.reason
    assert learn_anchors([(truth, None), (truth, None)]) is None


def _model(config=None, anchors=None):
    """A minimal cuboid model with the given feature config and anchors."""
    from drake_hiergrasp.features.model import EffectorModel, FeatureConfig, GraspModel

    eff = {
        e: EffectorModel([(1, 2, 3)], np.zeros((1, 2, 3)), np.zeros(1))
        for e in ("hand_frame", "thumb_tip", "index_tip")
    }
    return GraspModel(
        "hier-feat",
        "cuboid",
        "squeezenet1_1",
        ("fire7", "fire8", "fire9"),
        config or FeatureConfig(),
        [1],
        {"1": [2], "1/2": [3]},
        eff,
        anchors=anchors,
    )


def _with_meta(path, out, change):
    """A copy of the model file ``path`` at ``out`` with ``change(meta)`` applied to its
    metadata (a damaged file, as a user's disk or editor could leave it)."""
    import io
    import json
    import zipfile

    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    meta = json.loads(np.load(io.BytesIO(members["meta.npy"])).item())
    change(meta)
    buf = io.BytesIO()
    np.save(buf, np.array(json.dumps(meta)))
    members["meta.npy"] = buf.getvalue()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for n, b in members.items():
            z.writestr(n, b)
    return out


def test_anchors_survive_the_model_file(tmp_path):
    """Saved and loaded with a model; a damaged anchors field is refused by name."""
    from drake_hiergrasp.errors import ModelFileError
    from drake_hiergrasp.features.model_io import load_model, save_model

    a = learn_anchors(_demos(BOXES))
    path = save_model(_model(anchors=a), tmp_path / "m.npz")
    back = load_model(path).anchors
    assert isinstance(back, Anchors) and back.snap == a.snap
    assert back.rules == {k: {n: tuple(r) for n, r in v.items()} for k, v in a.rules.items()}
    assert back.config == AnchorConfig()
    assert back.max_size == pytest.approx(a.max_size)

    def damage(meta):
        meta["anchors"]["rules"]["thumb_tip"]["side"] = ["corner", 0.01]

    bad = _with_meta(path, tmp_path / "bad.npz", damage)
    with pytest.raises(ModelFileError, match=r"anchors\.rules\.thumb_tip\.side"):
        load_model(bad)

    def bad_size(meta):
        meta["anchors"]["max_size"] = -0.1

    with pytest.raises(ModelFileError, match=r"anchors\.max_size"):
        load_model(_with_meta(path, tmp_path / "bad_size.npz", bad_size))

    lined = learn_anchors(_demos(CYLINDERS, noise=0.001))
    back = load_model(save_model(_model(anchors=lined), tmp_path / "c.npz")).anchors
    assert back.line == pytest.approx(lined.line) and back.line_frame == "camera"

    def bad_line(meta):
        meta["anchors"]["line"] = [1.0, 0.0, 2.0]

    with pytest.raises(ModelFileError, match=r"anchors\.line"):
        load_model(_with_meta(path, tmp_path / "bad_line.npz", bad_line))

    def bad_frame(meta):
        meta["anchors"]["line_frame"] = "world"

    with pytest.raises(ModelFileError, match=r"anchors\.line_frame"):
        load_model(_with_meta(path, tmp_path / "bad_frame.npz", bad_frame))


def test_the_demonstrations_direction_picks_the_side():
    """Box grasps close across the face toward the camera: a voted line turned 60 deg onto
    the other side of the footprint is put back on the demonstrated side."""
    a = learn_anchors(_demos(BOXES))
    assert a.snap and a.direction is not None
    ext, truth = box(0.09, 0.06, 0.12, 0.4)
    centre = (truth["thumb_tip"] + truth["index_tip"]) / 2
    voted = {k: _rot(np.radians(60)) @ (p - centre) + centre for k, p in truth.items()}
    out = anchor_grasp(voted, ext, a)
    for k in ("thumb_tip", "index_tip"):
        assert np.linalg.norm(out.points_C[k] - truth[k]) < 0.006
    # Without the learned direction the nearest side to the voted line is the wrong one.
    wrong = anchor_grasp(voted, ext, dataclasses.replace(a, direction=None))
    assert np.linalg.norm(wrong.points_C["thumb_tip"] - truth["thumb_tip"]) > 0.02


def test_the_hand_follows_its_tips_unless_the_object_places_it_clearly_better():
    """``hand_anchor``: 'tips' anchors the hand frame to the tips' midpoint on every axis;
    'any' to the best-fitting anchor; 'prefer-tips' (the default) to the tips unless an
    anchor on the object's extent fits the demonstrations clearly better
    (``HAND_TIPS_TOLERANCE``). Here the hand is 6 cm beyond the box's left face (9 cm from
    its tips along the side: the tips fit it as well as the face does) and at 0.7 of the
    box's height (only the extent's fraction of the top fits that)."""
    from drake_hiergrasp.features.anchoring import HAND_TIPS_TOLERANCE

    demos = _demos(BOXES)
    fits = {m: learn_anchors(demos, hand_anchor=m) for m in ("tips", "any", "prefer-tips")}
    assert all(r[0] == "tips" for r in fits["tips"].rules["hand_frame"].values())
    for axis in ("grasp", "side", "up"):
        best, tips = fits["any"].spread["hand_frame"][axis], fits["tips"].spread["hand_frame"][axis]
        assert best <= tips + 1e-12
        want = fits["any"] if best < HAND_TIPS_TOLERANCE * tips else fits["tips"]
        assert fits["prefer-tips"].rules["hand_frame"][axis] == want.rules["hand_frame"][axis]
    assert fits["prefer-tips"].rules["hand_frame"]["up"][0] == "fraction"
    assert fits["prefer-tips"].rules["hand_frame"]["side"][0] == "tips"
    # The tips' own rules and the snap do not depend on where the hand is anchored.
    for m in ("tips", "any"):
        assert fits[m].snap == fits["prefer-tips"].snap
        for k in ("thumb_tip", "index_tip"):
            assert fits[m].rules[k] == fits["prefer-tips"].rules[k]
    with pytest.raises(ValueError, match="hand_anchor"):
        learn_anchors(demos, hand_anchor="palm")


def test_a_hand_that_follows_its_tips_goes_all_the_way_however_far_its_vote():
    """The fade that leaves a far anchor alone (another object's extent) does not apply to
    the tips, which are the grasp's own: a hand voted 25 cm off lands at its tips' offset."""
    a = learn_anchors(_demos(BOXES), hand_anchor="tips")
    ext, truth = box(0.10, 0.06, 0.12, 0.0)
    assert 0.25 > 2 * a.config.hand_max_shift
    voted = dict(truth, hand_frame=truth["hand_frame"] + np.array([0.0, 0.25, 0.0]))
    out = anchor_grasp(voted, ext, a)
    assert np.linalg.norm(out.points_C["hand_frame"] - truth["hand_frame"]) < 0.01


def test_the_hand_anchor_survives_the_model_file_and_a_bad_one_is_refused(tmp_path):
    """``FeatureConfig.hand_anchor`` is saved with the model; a value that is not one of
    ``HAND_ANCHORS`` is refused by name when the file is read."""
    from drake_hiergrasp.errors import ModelFileError
    from drake_hiergrasp.features.model import FeatureConfig
    from drake_hiergrasp.features.model_io import load_model, save_model

    anchors = learn_anchors(_demos(BOXES), hand_anchor="any")
    m = _model(FeatureConfig(hand_anchor="any"), anchors)
    path = save_model(m, tmp_path / "m.npz")
    assert load_model(path).config.hand_anchor == "any"

    def damage(meta):
        meta["config"]["hand_anchor"] = "palm"

    with pytest.raises(ModelFileError, match=r"hand_anchor"):
        load_model(_with_meta(path, tmp_path / "bad.npz", damage))


def test_stray_pixels_trailing_from_a_box_do_not_turn_its_footprint_sides():
    """A streak of mixed depth pixels trailing 15 cm from a box's corner along the view
    (m2t2_real's boxes) set the old rectangle's diagonal; the sides follow the box. (Last
    in this file: ``box`` draws from the module's generator.)"""
    yaw = np.radians(20.0)
    ext, _ = box(0.11, 0.05, 0.12, yaw)
    corner = ext.points[np.argmax(ext.points[:, 0] + ext.points[:, 1])]
    streak = corner + np.linspace(0.01, 0.15, 40)[:, None] * np.array([0.6, 0.8, -0.3])
    streak[:, 2] = np.clip(streak[:, 2], 0.01, None)
    stray = extent(np.concatenate([ext.points, streak]))
    for e in (ext, stray):
        u, _ = footprint_sides(e)
        off = np.degrees(np.arctan2(u[1], u[0]) - yaw) % 90
        assert min(off, 90 - off) < 2.0, off


def test_the_footprint_angle_is_the_boxes_however_its_points_are_sampled():
    """Twenty samplings of one box's top and seen face (as cameras at other resolutions give
    them: 400 or 1,500 points, 2 mm of noise): the angle of least averaged area is the box's
    within 2.5 deg every time and 1 deg on average; the average over nearby angles does not
    move the minimum of a rectangle's area, which is symmetric about it."""
    from drake_hiergrasp.features.anchoring import footprint_angle

    rng = np.random.default_rng(11)
    yaw = np.radians(25.0)
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    off = []
    for i in range(20):
        n = 400 if i % 2 else 1500
        top = rng.uniform([-0.055, -0.025], [0.055, 0.025], (n, 2))
        front = np.column_stack([rng.uniform(-0.055, 0.055, n // 2), np.full(n // 2, -0.025)])
        xy = np.concatenate([top, front]) @ R.T + rng.normal(0, 0.002, (n + n // 2, 2))
        d = (np.degrees(footprint_angle(xy.astype(np.float32))) - 25.0) % 90
        off.append(min(d, 90 - d))
    assert max(off) < 2.5 and np.mean(off) < 1.0, off


def test_the_largest_demonstrated_footprint_is_learned():
    """``Anchors.max_size``: the longest footprint side among the demonstrated boxes (the
    13 cm one), measured between the points' 2 % quantiles."""
    a = learn_anchors(_demos(BOXES))
    assert a.max_size == pytest.approx(0.13, abs=0.006)
    ext, _ = box(0.20, 0.06, 0.12, 0.4)
    assert footprint_size(ext) == pytest.approx(0.20, abs=0.01)


def test_touching_objects_in_one_region_are_split_at_their_depth_edge():
    """A ball standing in front of a box, touching it in the image: one region above the
    table, two parts where the depth jumps; a sloped face (2 mm a pixel) stays whole."""
    rows, cols = np.mgrid[0:120, 0:160]
    depth = np.full((120, 160), 1.2, np.float32)  # the table, outside the mask
    box_px = (rows >= 20) & (rows < 90) & (cols >= 30) & (cols < 90)
    ball_px = (rows - 70) ** 2 + (cols - 105) ** 2 < 18**2
    depth[box_px] = 0.80 + 0.002 * (rows[box_px] - 20)  # the box's face, sloped
    depth[ball_px] = 0.72
    parts = depth_parts(depth, box_px | ball_px)
    assert len(parts) == 2
    for truth in (box_px & ~ball_px, ball_px):
        best = max(parts, key=lambda m: (m & truth).sum() / (m | truth).sum())
        assert (best & truth).sum() / (best | truth).sum() > 0.8  # less its rim
    assert len(depth_parts(depth, box_px)) == 1
    tiny = np.zeros_like(box_px)
    tiny[5:10, 5:10] = True
    assert [m.sum() for m in depth_parts(depth, tiny)] == [25]  # too small to split: as given
