"""The R2 grasping dataset: demonstrations obey the paper's rules, storage is safe."""

import shutil

import h5py
import numpy as np
import pytest
from pydrake.math import RigidTransform

from drake_hiergrasp.dataset.generate import (
    DatasetConfig,
    DatasetGenerator,
    generate,
    plan_jobs,
)
from drake_hiergrasp.dataset.inspect import inspect, project
from drake_hiergrasp.dataset.store import (
    DatasetError,
    DatasetWriter,
    GraspDataset,
    seal_dataset,
)
from drake_hiergrasp.robot.joints import PALM_CENTER_H
from drake_hiergrasp.robot.r2 import HAND_FRAME, R2Config, add_r2


def tiny_config(seed=7) -> DatasetConfig:
    return DatasetConfig(
        seed=seed,
        records_per_object=2,
        clutter_per_type=1,
        novel_per_object=1,
        objects=["yellow_jar", "brillo_box"],
        novel_objects=["basil_container", "ritz_box"],
    )


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("ds") / "tiny.h5"
    summary = generate(tiny_config(), path, progress=False)
    return path, summary


@pytest.fixture(scope="module")
def records(tiny_dataset):
    with GraspDataset.open(tiny_dataset[0]) as ds:
        return [ds[i] for i in range(len(ds))]


def test_demo_plan_keeps_the_small_datasets_novel_scenes():
    """The demo's trials stand where the small dataset's novel scenes put the objects."""
    from drake_hiergrasp.dataset.generate import demo_config, small_config

    jobs = plan_jobs(demo_config())
    single = [j for j in jobs if j.split == "single"]
    assert len(single) == 60 and len({j.target for j in single}) == 12
    novel = [(j.target, list(j.seed)) for j in jobs if j.split == "novel"]
    small = [(j.target, list(j.seed)) for j in plan_jobs(small_config()) if j.split == "novel"]
    assert novel == small and [t for t, _ in novel] == ["tumbler", "cracker_box"]


def test_full_dataset_plan_has_the_papers_counts():
    jobs = plan_jobs(DatasetConfig())
    single = [j for j in jobs if j.split == "single"]
    assert len(single) == 120
    assert {j.target: sum(1 for k in single if k.target == j.target) for j in single} == {
        j.target: 10 for j in single
    }
    clutter = [j for j in jobs if j.split == "clutter"]
    assert len(clutter) == 24
    assert len([j for j in jobs if j.split == "novel"]) == 50


def test_tiny_dataset_counts_and_selection(tiny_dataset):
    with GraspDataset.open(tiny_dataset[0]) as ds:
        assert len(ds) == 8
        assert ds.counts()["single"] == {"yellow_jar": 2, "brillo_box": 2}
        assert len(ds.select(split="clutter")) == 2
        assert ds.objects(split="novel") == ["basil_container", "ritz_box"]
        assert ds.select(grasp_type="cylinder", split="single") == [0, 1]
        assert ds.select(object_name="brillo_box", split="single") == [2, 3]


def box_signed_distance(p: np.ndarray, h: np.ndarray) -> float:
    """Signed distance of point p from a centred box of half sizes h (negative inside)."""
    q = np.abs(p) - h
    return float(np.linalg.norm(np.maximum(q, 0)) + min(q.max(), 0.0))


def _world(record, p_C):
    return record.frame.X_WC.multiply(p_C)


def test_demonstrations_follow_the_grasp_rules(records):
    from drake_hiergrasp.scene.objects import load_object_set

    specs = load_object_set("training") | load_object_set("novel")
    for r in records:
        spec = specs[r.object_name]
        X_OW = r.X_WO.inverse()
        p_OT, p_OI = X_OW.multiply(_world(r, r.p_CT)), X_OW.multiply(_world(r, r.p_CI))
        h = spec.half_extents()
        if r.object_type == "cylinder":
            for p in (p_OT, p_OI):
                assert abs(np.linalg.norm(p[:2]) - h[0]) < 0.005, r.record_id
                assert abs(p[2]) < h[2]
            # Enveloping from the right (image right = camera +x): the palm on that half,
            # both tips past the equator on the far half, pulling the cylinder in.
            right_W = r.frame.X_WC.rotation().matrix()[:, 0]
            c = r.X_WO.translation()
            for p_C in (r.p_CT, r.p_CI):
                assert (_world(r, p_C) - c) @ right_W < 0, r.record_id
            X_CH = np.asarray(r.X_CF[HAND_FRAME])
            palm_C = X_CH[:3, :3] @ PALM_CENTER_H + X_CH[:3, 3]
            assert (_world(r, palm_C) - c) @ right_W > h[0], r.record_id
        else:
            # Each tip within 5 mm of a face of the box (outside by at most 5 mm, inside
            # by at most 2 mm), thumb and index on opposite faces.
            for p in (p_OT, p_OI):
                assert -0.002 <= box_signed_distance(p, h) <= 0.005, r.record_id
            axis_T = int(np.argmin(np.abs(h - np.abs(p_OT))))
            axis_I = int(np.argmin(np.abs(h - np.abs(p_OI))))
            assert axis_T == axis_I and np.sign(p_OT[axis_T]) != np.sign(p_OI[axis_I])
            # Thumb on the front face: the one nearer the camera.
            cam = r.frame.X_WC.translation()
            assert np.linalg.norm(_world(r, r.p_CT) - cam) < np.linalg.norm(_world(r, r.p_CI) - cam)
        assert r.demo_min_distance > -0.002, f"{r.record_id} penetrates"


def test_demonstrations_respect_joint_limits(records):
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    add_r2(plant, R2Config())
    plant.Finalize()
    for r in records:
        for name, q in zip(r.joint_names, r.q):
            j = plant.GetJointByName(name)
            assert j.position_lower_limits()[0] - 1e-6 <= q <= j.position_upper_limits()[0] + 1e-6


def test_object_visible_and_points_project_onto_it(records):
    import cv2

    for r in records:
        mask = r.object_mask()
        assert mask.sum() > 400, r.record_id
        # Enough of the object is above the table (depth nearer than the table plane).
        grown = cv2.dilate(mask.astype(np.uint8), np.ones((25, 25), np.uint8)) > 0
        for p_C in (r.p_CT, r.p_CI):
            u, v = project(p_C, r.frame.K)
            assert grown[int(round(v)), int(round(u))], f"{r.record_id}: tip off the object"


def test_clutter_has_one_target_among_distractors(records):
    for r in records:
        if r.split != "clutter":
            assert len(r.scene_objects) == 1
            continue
        types = [o["type"] for o in r.scene_objects]
        assert types.count(r.object_type) == 1
        assert 3 <= types.count("distractor") <= 6


def one_record(seed: int, object_name: str):
    """The first single-object record of a one-object dataset, from a fresh generator."""
    config = DatasetConfig(
        seed=seed,
        records_per_object=1,
        clutter_per_type=0,
        novel_per_object=0,
        objects=[object_name],
        novel_objects=["tumbler"],
    )
    return DatasetGenerator(config).make_record(plan_jobs(config)[0])


def test_same_seed_gives_identical_arrays():
    a, b = one_record(11, "cube_box"), one_record(11, "cube_box")
    np.testing.assert_array_equal(a.frame.color, b.frame.color)
    np.testing.assert_array_equal(a.frame.depth, b.frame.depth)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.X_WO.GetAsMatrix4(), b.X_WO.GetAsMatrix4())


def test_round_trip_is_exact(tmp_path):
    record = one_record(3, "tazo_box")
    path = tmp_path / "one.h5"
    w = DatasetWriter(path, {}, record.joint_names, list(record.X_CF), record.frame.depth.shape)
    w.append(record)
    w.close()
    with GraspDataset.open(path) as ds:
        back = ds[0]
    np.testing.assert_array_equal(back.frame.color, record.frame.color)
    np.testing.assert_array_equal(back.frame.depth, record.frame.depth)  # NaNs included
    np.testing.assert_array_equal(back.frame.label, record.frame.label)
    np.testing.assert_array_equal(back.q, record.q)
    for name in record.X_CF:
        np.testing.assert_array_equal(back.X_CF[name], record.X_CF[name])
    assert back.lights == record.lights and back.record_id == record.record_id
    assert isinstance(back.frame.X_WC, RigidTransform)


def test_reader_rejects_truncated_other_version_and_incomplete(tiny_dataset, tmp_path):
    path = tiny_dataset[0]
    cut = tmp_path / "cut.h5"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="truncated"):
        GraspDataset.open(cut)
    other = tmp_path / "v9.h5"
    shutil.copy(path, other)
    with h5py.File(other, "a") as f:
        f.attrs["schema_version"] = 9
    with pytest.raises(DatasetError, match="without re-sealing"):
        GraspDataset.open(other)  # edited without re-sealing
    seal_dataset(other)
    with pytest.raises(DatasetError, match="schema version 9"):
        GraspDataset.open(other)
    missing = tmp_path / "missing.h5"
    shutil.copy(path, missing)
    with h5py.File(missing, "a") as f:
        del f["p_CT"]
    seal_dataset(missing)
    with pytest.raises(DatasetError, match="p_CT"):
        GraspDataset.open(missing)
    with pytest.raises(DatasetError, match="no dataset"):
        GraspDataset.open(tmp_path / "nothing.h5")


def test_writing_never_overwrites(tiny_dataset):
    path = tiny_dataset[0]
    before = path.stat().st_mtime_ns
    with pytest.raises(FileExistsError, match="already exists"):
        generate(tiny_config(), path, progress=False)
    with pytest.raises(FileExistsError):
        DatasetWriter(path, {}, [], [], (4, 4))
    assert path.stat().st_mtime_ns == before


def test_inspect_writes_contact_sheets(tiny_dataset, tmp_path):
    summary = inspect(tiny_dataset[0], tmp_path)
    assert set(summary["files"]) == {"single", "clutter", "novel"}
    for f in summary["files"].values():
        assert f.stat().st_size > 10000
    assert "| single | yellow_jar | cylinder | 2 |" in summary["table"]
