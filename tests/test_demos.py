"""``hiergrasp demos import``: real frames with grasp points or an object pose become
dataset records that learning reads like rendered ones."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from drake_hiergrasp.cli import main
from drake_hiergrasp.dataset.demos import DemoError, read_demo
from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.perception.segmentation import segment_object
from drake_hiergrasp.real_frames import pose_ground_truth, real_targets, write_pose_demos

ROOT = Path(__file__).resolve().parents[2] / "shared" / "real_tabletop"


@pytest.fixture(scope="module")
def posed(tmp_path_factory):
    if not ROOT.is_dir():
        assert not os.environ.get("CI"), f"{ROOT} is missing in CI"
        pytest.skip("shared/real_tabletop is not beside the checkout")
    targets = [t for t in real_targets(ROOT, {}) if t.X_CO is not None]
    chosen = [next(t for t in targets if t.name == n) for n in ("003_cracker_box", "025_mug")]
    out = tmp_path_factory.mktemp("demos")
    return chosen, write_pose_demos(chosen, ROOT, out)


def test_import_round_trip(posed, tmp_path, capsys):
    targets, folders = posed
    # A third demonstration gives the grasp points themselves (the cracker box's rule).
    pts = tmp_path / "points_demo"
    pts.mkdir()
    for name in ("color.png", "depth.npy", "intrinsics.json"):
        (pts / name).write_bytes((folders[0] / name).read_bytes())
    demo = read_demo(folders[0])
    gt = pose_ground_truth(
        targets[0], segment_object(demo.frame, target=targets[0].target()).plane_C
    )
    hand = (gt["thumb_tip"] + gt["index_tip"]) / 2 + np.array([-0.08, 0.0, 0.0])
    points = {"hand_frame": hand.tolist()} | {k: v.tolist() for k, v in gt.items()}
    (pts / "grasp.json").write_text(
        json.dumps({"object_type": "cuboid", "object_name": "box_points", "points_C": points})
    )
    out = tmp_path / "real.h5"
    rc = main(["demos", "import", *map(str, folders), str(pts), "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    with GraspDataset.open(out) as ds:
        assert len(ds) == 3
        assert sorted(ds.select(grasp_type="cuboid", split="single")) == [0, 2]
        records = [ds[i] for i in range(3)]
    # Posed demonstrations: R2's tips where the grasp rule puts them (within the IK's
    # tolerances, about half a centimetre), seen by the real camera.
    for r, t in zip(records[:2], targets):
        plane = segment_object(r.frame, target=t.target()).plane_C
        g = pose_ground_truth(t, plane)
        assert np.linalg.norm(r.p_CT - g["thumb_tip"]) < 0.01
        assert np.linalg.norm(r.p_CI - g["index_tip"]) < 0.01
        assert r.frame.color.shape == (480, 640, 3) and r.object_mask().sum() > 500
        assert len(r.q) == len(r.joint_names) and np.isfinite(r.q).all()
    # Given points are kept as given; the hand posture comes from R2's solved hand.
    assert np.allclose(records[2].p_CT, gt["thumb_tip"]) and np.allclose(records[2].p_CH, hand)
    assert np.isfinite(records[2].q).all()
    # Nothing is overwritten without --force.
    assert main(["demos", "import", str(pts), "--out", str(out)]) == 2


def test_bad_demonstrations_are_one_line(posed, tmp_path):
    _, folders = posed
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("color.png", "depth.npy", "intrinsics.json"):
        (bad / name).write_bytes((folders[0] / name).read_bytes())
    with pytest.raises(DemoError, match="no grasp.json"):
        read_demo(bad)
    for grasp, needle in (
        ({"object_type": "sphere"}, "object_type must be one of"),
        ({"object_type": "cuboid"}, "must give points_C"),
        ({"object_type": "cuboid", "points_C": {"thumb_tip": [0, 0]}}, "3 finite numbers"),
        (
            {
                "object_type": "cuboid",
                "object": {"shape": "cuboid", "size": [0.1, 0.1], "X_CO": []},
            },
            "object.size must be 3 lengths",
        ),
        (
            {
                "object_type": "cuboid",
                "object": {
                    "shape": "cuboid",
                    "size": [0.1, 0.1, 0.1],
                    "X_CO": np.diag([2, 1, 1, 1]).tolist(),
                },
            },
            "rigid 4x4",
        ),
    ):
        (bad / "grasp.json").write_text(json.dumps(grasp))
        with pytest.raises(DemoError, match=needle):
            read_demo(bad)
