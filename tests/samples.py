"""Small valid input files for every loader, written in milliseconds (no rendering): the
seeds of the fuzz tests (``test_loaders_fuzz.py``), the bad-input tests and
``benchmarks/fuzz_campaign.py``."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

H, W = 24, 32
JOINTS = ["j0", "j1", "j2"]
HAND_FRAMES = ["hand", "thumb", "index"]


def pose(rpy=(0.1, -0.2, 0.3), p=(0.4, 0.1, 0.9)) -> np.ndarray:
    return RigidTransform(RollPitchYaw(*rpy), list(p)).GetAsMatrix4()


def K_matrix() -> np.ndarray:
    return np.array([[30.0, 0, W / 2], [0, 30.0, H / 2], [0, 0, 1]])


def record(i: int = 0):
    """A synthetic ``GraspRecord`` of an H x W frame."""
    from drake_hiergrasp.dataset.store import GraspRecord
    from drake_hiergrasp.sensing.frame import RgbdFrame

    rng = np.random.default_rng(i)
    depth = rng.uniform(0.5, 1.0, (H, W)).astype(np.float32)
    depth[0, 0] = np.nan
    frame = RgbdFrame(
        rng.integers(0, 255, (H, W, 3), dtype=np.uint8),
        depth,
        K_matrix(),
        RigidTransform(pose()),
        rng.integers(0, 3, (H, W)).astype(np.int32),
    )
    return GraspRecord(
        record_id=f"rec{i}",
        split=("single", "clutter", "novel")[i % 3],
        object_name="maxwell_can",
        object_type="cylinder",
        frame=frame,
        X_WO=RigidTransform(pose((0, 0, 0.5), (0.6, 0.2, 0.8))),
        q=np.linspace(0, 1, len(JOINTS)),
        joint_names=list(JOINTS),
        X_CF={n: pose((0.1 * k, 0, 0), (0, 0, 0.8)) for k, n in enumerate(HAND_FRAMES)},
        p_CH=np.array([0.0, 0.0, 0.8]),
        p_CT=np.array([0.01, 0.0, 0.8]),
        p_CI=np.array([-0.01, 0.0, 0.8]),
        object_label=2,
        lights=[{"type": "directional"}],
        scene_objects=[{"name": "maxwell_can", "type": "cylinder"}],
        seed=i,
        demo_attempts=1,
        demo_min_distance=0.001,
    )


def write_dataset(path: Path, n: int = 3) -> Path:
    from drake_hiergrasp.dataset.store import DatasetWriter

    w = DatasetWriter(path, {"seed": 1}, list(JOINTS), list(HAND_FRAMES), (H, W))
    for i in range(n):
        w.append(record(i))
    return w.close()


def write_frame_files(folder: Path) -> dict[str, Path]:
    """color.png, depth.npy, depth16.png (scale 1000), intrinsics.json, pose.json,
    pose.npy, pose.tf of one H x W frame."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    color = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    depth = rng.uniform(0.6, 0.9, (H, W)).astype(np.float32)
    files = {
        "color": folder / "color.png",
        "depth": folder / "depth.npy",
        "depth16": folder / "depth16.png",
        "intrinsics": folder / "intrinsics.json",
        "pose_json": folder / "pose.json",
        "pose_npy": folder / "pose.npy",
        "pose_tf": folder / "pose.tf",
    }
    cv2.imwrite(str(files["color"]), color[:, :, ::-1])
    np.save(files["depth"], depth)
    cv2.imwrite(str(files["depth16"]), (depth * 1000).astype(np.uint16))
    K = K_matrix()
    files["intrinsics"].write_text(
        json.dumps({"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]})
    )
    X = pose()
    files["pose_json"].write_text(json.dumps({"X_WC": X.tolist()}))
    np.save(files["pose_npy"], X)
    files["pose_tf"].write_text(
        "camera\nworld\n"
        + " ".join(f"{v:.9f}" for v in X[:3, 3])
        + "\n"
        + "\n".join(" ".join(f"{v:.9f}" for v in row) for row in X[:3, :3])
        + "\n"
    )
    return files


def model():
    """A small synthetic hier-feat ``GraspModel`` (squeezenet1_1 roles, 3 demonstrations)."""
    from drake_hiergrasp.features.model import (
        EFFECTORS,
        EffectorModel,
        FeatureConfig,
        GraspModel,
        HandPosture,
    )
    from drake_hiergrasp.robot.r2 import HAND_JOINTS

    rng = np.random.default_rng(5)
    feats = [(1,), (1, 3), (1, 3, 4), (2, 7, 9)]
    effectors = {}
    for e in EFFECTORS:
        offs = rng.normal(0, 0.05, (len(feats), 3, 3))
        offs[0, 1] = np.nan  # not located in one demonstration
        effectors[e] = EffectorModel(list(feats), offs, rng.uniform(1e-4, 1e-3, len(feats)))
    return GraspModel(
        method="hier-feat",
        object_type="cylinder",
        backbone="squeezenet1_1",
        roles=("fire7", "fire8", "fire9"),
        config=FeatureConfig(),
        conv5=[1, 2],
        tree={"1": [3], "2": [7], "1/3": [4], "2/7": [9]},
        effectors=effectors,
        training_records=["rec0", "rec1", "rec2"],
        posture=HandPosture(np.eye(3), np.zeros(len(HAND_JOINTS)), np.array([0.0, 0.02, 0.0])),
        conv5_reference=[1.5, 2.0],
    )


def write_model(path: Path) -> Path:
    from drake_hiergrasp.features.model_io import save_model

    return save_model(model(), path, overwrite=True)
