"""``hiergrasp predict`` on real RGB-D frames (Primesense .npy, TUM 16-bit PNG) and the
errors a user can act on."""

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from drake_hiergrasp.cli import main

REAL = Path(__file__).resolve().parents[2] / "shared" / "real_rgbd"


@pytest.fixture(scope="module")
def real():
    if not REAL.is_dir():
        # CI always has shared/ beside the clone; only a bare checkout elsewhere lacks it.
        assert not os.environ.get("CI"), f"{REAL} is missing in CI"
        pytest.skip("shared/real_rgbd is not beside the checkout")
    return REAL


def _primesense(real, k: int = 4) -> list[str]:
    """The options of primesense_single frame ``k`` with its intrinsics and camera pose."""
    return [
        "--color",
        str(real / "primesense_single" / f"color_{k}.png"),
        "--depth",
        str(real / "primesense_single" / f"depth_{k}.npy"),
        "--intrinsics",
        str(real / "primesense.intr"),
        "--pose",
        str(real / "primesense.tf"),
    ]


def _run(args, capsys):
    rc = main(args)
    cap = capsys.readouterr()
    return rc, cap.out + cap.err


def test_predict_on_a_primesense_frame(real, small_models, tmp_path, capsys):
    out = tmp_path / "ps"
    rc, text = _run(
        [
            "predict",
            "--model",
            str(small_models["cuboid"]),
            *_primesense(real),
            "--out",
            str(out),
        ],
        capsys,
    )
    # A grasp of the renders-trained small model, or no grasp with its reason: never a
    # grasp under the mat (issue 12: the cuboid model used to put both tips 1-2 cm below).
    assert rc in (0, 1), text
    data = json.loads((out / "grasp.json").read_text())
    assert "chose object" in text and data["chosen_object"]["box"]
    if rc == 1:
        assert not data["grasp_found"] and data["reason"].startswith(("no grasp", "too few"))
        return
    for e in ("hand_frame", "thumb_tip", "index_tip"):
        p_C = np.array(data["points_C"][e])
        assert 0.3 < p_C[2] < 1.5  # in front of the overhead camera, near the mat
        assert len(data["votes"][e]) >= 1
    # World frame: the .tf pose puts the camera about 0.87 m above the world origin.
    assert abs(np.array(data["points_W"]["thumb_tip"])[2]) < 0.3
    assert cv2.imread(str(out / "grasp.png")) is not None


def test_predict_on_a_tum_frame_with_fx_options(real, small_models, tmp_path, capsys):
    out = tmp_path / "tum"
    args = [
        "predict",
        "--model",
        str(small_models["cuboid"]),
        "--color",
        str(real / "tum" / "TUM_color.png"),
        "--depth",
        str(real / "tum" / "TUM_depth.png"),
        "--fx",
        "525",
        "--fy",
        "525",
        "--cx",
        "319.5",
        "--cy",
        "239.5",
        "--out",
        str(out),
    ]
    rc, text = _run(args, capsys)
    assert rc == 2 and "--depth-scale" in text and "Traceback" not in text
    args += ["--depth-scale", "5000"]
    # The desk is a small part of this wide view, and the floor a larger plane: the desk is
    # the plane the objects stand on, and the chosen object is on it (image rows of the
    # desk top, not the floor below it).
    rc, text = _run(args, capsys)
    assert rc in (0, 1), text
    data = json.loads((out / "grasp.json").read_text())
    u0, v0, u1, v1 = data["chosen_object"]["box"]
    assert 150 < v1 < 290, data["chosen_object"]
    if rc == 0:
        assert (out / "grasp.png").exists()
        assert np.array(data["points_C"]["thumb_tip"])[2] < 2.5
    else:
        assert data["reason"]
    # The output folder is not overwritten without --force.
    rc, text = _run(args, capsys)
    assert rc == 2 and "--force" in text


NO_GRASP = object()


def test_predict_errors_are_one_clear_line(real, small_models, tmp_path, capsys):
    model = str(small_models["cuboid"])
    color = str(real / "primesense_single" / "color_0.png")
    depth_m = np.load(real / "primesense_single" / "depth_0.npy")
    mm = tmp_path / "depth_mm.npy"
    np.save(mm, depth_m * 1000)
    base = ["predict", "--model", model, "--color", color, "--out", str(tmp_path / "o")]
    cases = [
        (["--depth", str(mm), "--intrinsics", str(real / "primesense.intr")], "millimetres"),
        (["--depth", str(real / "primesense_single" / "depth_0.npy")], "intrinsics"),
        (
            [
                "--depth",
                str(tmp_path / "missing.npy"),
                "--fx",
                "1",
                "--fy",
                "1",
                "--cx",
                "1",
                "--cy",
                "1",
            ],
            "does not exist",
        ),
        (["--depth", str(real / "primesense_single" / "depth_0.npy"), "--fx", "525"], "all four"),
    ]
    # A frame where the renders-trained small model's vote is no grasp it can stand by (too
    # few features fire, or the tips land under the mat): said so, not guessed. (The
    # anchoring moves this vote onto the box, so the vote alone is asked for.)
    cases.append(
        (
            [
                "--depth",
                str(real / "primesense_single" / "depth_0.npy"),
                "--intrinsics",
                str(real / "primesense.intr"),
                "--no-anchor",
            ],
            NO_GRASP,
        )
    )
    for extra, needle in cases:
        rc, text = _run(base + extra, capsys)
        # Input errors exit 2; a grasp that was looked for and not found exits 1.
        assert rc == (1 if needle is NO_GRASP else 2), text
        if needle is NO_GRASP:
            assert "too few features fired" in text or "no grasp:" in text, text
        else:
            assert needle in text
        assert "Traceback" not in text
        assert len(text.strip().splitlines()) == 1
    truncated = tmp_path / "bad.npz"
    truncated.write_bytes(Path(model).read_bytes()[:200])
    rc, text = _run(
        [
            "predict",
            "--model",
            str(truncated),
            "--color",
            color,
            "--depth",
            str(real / "primesense_single" / "depth_4.npy"),
            "--intrinsics",
            str(real / "primesense.intr"),
        ],
        capsys,
    )
    assert rc == 2 and "truncated" in text
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), cv2.imread(color)[:240, :320])
    rc, text = _run(
        [
            "predict",
            "--model",
            model,
            "--color",
            str(small),
            "--depth",
            str(real / "primesense_single" / "depth_4.npy"),
            "--intrinsics",
            str(real / "primesense.intr"),
        ],
        capsys,
    )
    assert rc == 2 and "differ in size" in text


def test_predict_reports_the_anchoring_and_can_skip_it(real, small_models, tmp_path, capsys):
    """grasp.json says how far anchoring moved each point (``features.anchoring``);
    --no-anchor gives the vote itself and says so."""
    frame = [*_primesense(real), "--no-contact"]
    model = ["--model", str(small_models["cylinder"]), "--model", str(small_models["cuboid"])]
    rc1, text1 = _run(["predict", *model, *frame, "--out", str(tmp_path / "a")], capsys)
    rc0, text0 = _run(
        ["predict", *model, *frame, "--no-anchor", "--out", str(tmp_path / "v")], capsys
    )
    a = json.loads((tmp_path / "a" / "grasp.json").read_text())
    v = json.loads((tmp_path / "v" / "grasp.json").read_text())
    assert v["anchor_shift_m"] is None
    if rc1 != 0 or rc0 != 0:
        assert a["reason"] or v["reason"]
        return
    assert a["object_type"] == v["object_type"]
    shift = a["anchor_shift_m"]
    assert set(shift) == {"hand_frame", "thumb_tip", "index_tip"}
    for e, d in shift.items():
        # The anchored point is the voted one plus the reported shift.
        moved = np.array(v["points_C"][e]) + np.array(d)
        assert np.allclose(moved, a["points_C"][e], atol=1e-9), e
        assert np.linalg.norm(d) < 0.25
