"""The real-frame benchmark's pieces on the real table tops in ``../shared/real_tabletop``:
targets, ground truth from estimated poses, the judge, and ``predict`` with a target."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from drake_hiergrasp.cli import main
from drake_hiergrasp.experiments.real_frames import MARKED
from drake_hiergrasp.features.plausibility import plausibility
from drake_hiergrasp.perception.segmentation import SegmentationConfig, Target, segment_object
from drake_hiergrasp.real_frames import (
    downscale,
    pose_ground_truth,
    read_real_frame,
    real_targets,
)

ROOT = Path(__file__).resolve().parents[2] / "shared" / "real_tabletop"


@pytest.fixture(scope="module")
def root():
    if not ROOT.is_dir():
        assert not os.environ.get("CI"), f"{ROOT} is missing in CI"
        pytest.skip("shared/real_tabletop is not beside the checkout")
    return ROOT


@pytest.fixture(scope="module")
def targets(root):
    return real_targets(root, json.loads(MARKED.read_text())["frames"])


def test_every_frame_has_targets_of_both_kinds(targets):
    frames = {(t.source, t.frame) for t in targets}
    assert len(frames) == 22
    kinds = {t.object_type for t in targets}
    assert kinds == {"cuboid", "cylinder"}
    # Objects held in the air by a robot are not table-top targets.
    assert not [t for t in targets if "held in" in t.name]
    by_source = {s: sum(t.source == s for t in targets) for s in {t.source for t in targets}}
    assert by_source["deepim_demo"] == 12 and by_source["uoc_demo"] >= 20


def test_the_grasp_rule_on_estimated_poses_passes_the_judge(root, targets):
    """The judge accepts the ground truth: the grasp rule on the posed objects, with a hand
    beside them, is plausible (the one exception allowed is the lying wood block, whose
    estimated pose puts its left edge off its mask)."""
    posed = [t for t in targets if t.X_CO is not None]
    assert len(posed) == 12
    ok = 0
    for t in posed:
        f = read_real_frame(root / t.source / t.frame)
        seg = segment_object(f, SegmentationConfig(), t.target())
        gt = pose_ground_truth(t, seg.plane_C)
        n = seg.up_C
        # Tips apart (the marker is 2 cm thick), above the table.
        assert np.linalg.norm(gt["thumb_tip"] - gt["index_tip"]) > 0.015
        assert min(float(p @ n + seg.plane_C[3]) for p in gt.values()) > 0
        mid = (gt["thumb_tip"] + gt["index_tip"]) / 2
        out = mid - t.X_CO[:3, 3]
        out -= (out @ n) * n
        pts = gt | {"hand_frame": mid + 0.08 * out / np.linalg.norm(out)}
        ok += plausibility(pts, f.depth, f.K, seg.objects[0], seg.plane_C).plausible
    assert ok >= 11


def test_the_support_plane_in_clutter_and_at_half_resolution(root):
    """m2t2 02: a wide 1280x720 view of a table top; the table plane is the same at
    640x360 (within 1 degree and 1 cm)."""
    f = read_real_frame(root / "m2t2_real" / "02")
    a = segment_object(f)
    b = segment_object(downscale(f))
    assert np.degrees(np.arccos(a.up_C @ b.up_C)) < 1.0
    assert abs(a.plane_C[3] - b.plane_C[3]) < 0.01
    # Objects cut by the image border are kept: M2T2's frames show objects at the edges.
    assert len(a.objects) >= 4
    # Which segmentations are known to be one object's (the anchoring's fade is for
    # the others): a mask target's; not the whole scene, one region picked from it, nor
    # what stands in a box (it can take in a neighbour).
    assert not a.one_object and not a.with_object(0).one_object
    mask = a.objects[0]
    named = segment_object(f, target=Target(mask=mask))
    assert named.one_object and named.with_object(0).one_object
    rows, cols = np.nonzero(mask)
    box = (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
    assert not segment_object(f, target=Target(roi=box)).one_object


def test_a_target_pixel_box_and_mask_name_the_same_object(root, targets):
    t = next(t for t in targets if t.source == "graspnet6dof_demo" and t.frame == "cheezit")
    f = read_real_frame(root / t.source / t.frame)
    rows, cols = np.nonzero(t.mask)
    box = (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
    at = (float(np.median(cols)), float(np.median(rows)))
    masks = [
        segment_object(f, target=Target(mask=t.mask)).objects[0],
        segment_object(f, target=Target(roi=box)).objects[0],
        segment_object(f, target=Target(at=at)).objects[0],
    ]
    for m in masks:
        iou = (m & t.mask).sum() / (m | t.mask).sum()
        assert iou > 0.8, iou
    with pytest.raises(Exception, match="outside the 640x480 image"):
        Target(at=(700.0, 10.0)).region((480, 640))


def _predict(args, capsys):
    rc = main(["predict", *args])
    cap = capsys.readouterr()
    return rc, cap.out + cap.err


def test_predict_with_a_target_and_two_models(root, small_models, tmp_path, capsys):
    folder = root / "uoc_demo" / "000000"
    base = [
        "--model",
        str(small_models["cuboid"]),
        "--model",
        str(small_models["cylinder"]),
        "--color",
        str(folder / "color.png"),
        "--depth",
        str(folder / "depth.npy"),
        "--intrinsics",
        str(folder / "intrinsics.json"),
    ]
    marked = json.loads(MARKED.read_text())["frames"]["uoc_demo/000000"]
    can = next(t for t in marked if t["name"] == "005_tomato_soup_can")
    u0, v0, u1, v1 = can["box"]
    for i, target in enumerate(
        (["--roi", f"{u0},{v0},{u1},{v1}"], ["--at", f"{(u0 + u1) / 2},{(v0 + v1) / 2}"])
    ):
        out = tmp_path / f"t{i}"
        rc, text = _predict(base + target + ["--out", str(out)], capsys)
        assert rc in (0, 1), text
        data = json.loads((out / "grasp.json").read_text())
        bu0, bv0, bu1, bv1 = data["chosen_object"]["box"]
        # The chosen object is the can: its box overlaps the marked one.
        iw = min(u1, bu1) - max(u0, bu0)
        ih = min(v1, bv1) - max(v0, bv0)
        assert iw > 0 and ih > 0 and iw * ih > 0.5 * (u1 - u0) * (v1 - v0), data
        scores = data["objects"][0]["conv5_scores"]
        assert set(scores) == {"cuboid", "cylinder"} and data["object_type"] in scores
        assert data["object_type"] == max(scores, key=scores.get)
        assert "conv-5 scores" in text
        if rc == 0:
            plane_ok = data["grasp_found"]
            assert plane_ok and set(data["points_C"]) == {"hand_frame", "thumb_tip", "index_tip"}
        else:
            assert data["reason"]
    # Without a target the features choose among the objects on the table.
    rc, text = _predict(base + ["--out", str(tmp_path / "free")], capsys)
    data = json.loads((tmp_path / "free" / "grasp.json").read_text())
    assert rc in (0, 1) and len(data["objects"]) >= 5
    rc, text = _predict(base + ["--at", "1,2,3", "--out", str(tmp_path / "bad")], capsys)
    assert rc == 2 and "expected 2 comma-separated numbers" in text
    rc, text = _predict(base + ["--at", "5,5", "--out", str(tmp_path / "bad2")], capsys)
    assert rc == 2 and "no object at pixel" in text


def test_working_frame_keeps_the_geometry():
    """A 1280-pixel frame is perceived at 640: K follows, so 3D points project where they
    did, and targets follow the frame."""
    from pydrake.math import RigidTransform

    from drake_hiergrasp.perception.masked_cnn import working_frame
    from drake_hiergrasp.sensing.frame import RgbdFrame

    K = np.array([[912.7, 0, 649.0], [0, 912.7, 363.3], [0, 0, 1]])
    color = np.zeros((720, 1280, 3), np.uint8)
    depth = np.full((720, 1280), 0.8, np.float32)
    small, s = working_frame(RgbdFrame(color, depth, K, RigidTransform()), 640)
    assert small.color.shape == (360, 640, 3) and s == 0.5
    p = np.array([0.1, -0.05, 0.8])

    def project(K, p):
        return np.array([K[0, 0] * p[0] / p[2] + K[0, 2], K[1, 1] * p[1] / p[2] + K[1, 2]])

    # Pixel centres: u' + 0.5 = (u + 0.5) / 2.
    assert np.allclose(project(small.K, p) + 0.5, (project(K, p) + 0.5) / 2)
    assert Target(roi=(100, 50, 300, 250)).scaled(s, (360, 640)).roi == (50, 25, 150, 125)
    m = np.zeros((720, 1280), bool)
    m[100:200, 400:600] = True
    assert Target(mask=m).scaled(s, (360, 640)).mask.sum() == 50 * 100
    same, s1 = working_frame(small, 640)
    assert same is small and s1 == 1.0
