"""The fast paths against their references on real renders: table removal with RANSAC on a
subsample against RANSAC on the whole cloud, prediction through both, the heights'
closed form against the back-projected points, and learning with per-record memos (as
cross-validation shares them between folds) against learning from scratch."""

import dataclasses

import numpy as np
import pytest

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.errors import NoGraspError
from drake_hiergrasp.features.learning import FeatureLearner
from drake_hiergrasp.features.model import EFFECTORS
from drake_hiergrasp.features.model_io import load_model
from drake_hiergrasp.features.prediction import predict
from drake_hiergrasp.perception.segmentation import (
    SegmentationConfig,
    _heights,
    segment_object,
)

FULL = SegmentationConfig(ransac_points=0)
"""The reference: RANSAC searches the whole (strided) cloud; the default searches a
subsample, and both settle the plane by refitting (``SegmentationConfig.refits``)."""


@pytest.fixture(scope="module")
def frames(small_dataset):
    with GraspDataset.open(small_dataset) as ds:
        return [(ds[i].record_id, ds[i].frame) for i in range(len(ds))]


def test_subsampled_ransac_finds_the_full_clouds_plane(frames):
    """The same table plane (to 0.1 mm and 0.05 deg) and the same object masks, pixel for
    pixel, on every render of the small dataset."""
    for rid, frame in frames:
        fast, ref = segment_object(frame), segment_object(frame, FULL)
        angle = np.degrees(np.arccos(min(1.0, float(fast.up_C @ ref.up_C))))
        assert angle < 0.05 and abs(fast.plane_C[3] - ref.plane_C[3]) < 1e-4, rid
        assert np.array_equal(fast.raw_mask, ref.raw_mask), rid
        assert np.array_equal(fast.mask, ref.mask), rid


def test_the_plane_does_not_depend_on_threads_seed_or_search(frames):
    """open3d's RANSAC on several threads returns another hypothesis from run to run; the
    segmentation runs it on one thread and settles the plane by refitting, so repeated
    runs, another seed and the full search give one plane."""
    import open3d as o3d

    before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(2)
    try:
        for rid, frame in frames[:4]:
            planes = [segment_object(frame).plane_C for _ in range(3)]
            planes.append(segment_object(frame, SegmentationConfig(seed=7)).plane_C)
            planes.append(segment_object(frame, FULL).plane_C)
            for q in planes[1:]:
                assert np.abs(q - planes[0]).max() < 1e-4, rid
            assert np.array_equal(planes[0], planes[1]), rid
    finally:
        o3d.utility.set_max_threads(before)


def test_heights_closed_form_equals_the_back_projected_points(frames):
    frame = frames[0][1]
    plane = segment_object(frame).plane_C
    K, (h, w) = frame.K, frame.depth.shape
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    z = np.where(frame.depth > 0, frame.depth.astype(np.float64), np.nan)
    p = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z], -1)
    np.testing.assert_allclose(_heights(frame, plane), p @ plane[:3] + plane[3], atol=1e-12)


def test_prediction_is_the_reference_paths(small_dataset, small_models, squeezenet):
    """Predicting with the subsampled RANSAC gives the same fired features, feature
    locations and grasp points (to 0.1 mm) as with the full cloud's RANSAC."""
    with GraspDataset.open(small_dataset) as ds:
        records = [ds[i] for i in ds.select(split="clutter") + ds.select(split="novel")]
    compared = 0
    for r in records:
        fast_model = load_model(small_models[r.object_type])
        model = dataclasses.replace(
            fast_model, perception=dataclasses.replace(fast_model.perception, segmentation=FULL)
        )
        try:
            ref = predict(model, squeezenet, r.frame)
        except NoGraspError as e:
            with pytest.raises(NoGraspError, match=str(e).split(":")[0]):
                predict(fast_model, squeezenet, r.frame)
            continue
        fast = predict(fast_model, squeezenet, r.frame)
        for e in EFFECTORS:
            assert [v.feature for v in fast.votes[e]] == [v.feature for v in ref.votes[e]]
            for a, b in zip(fast.votes[e], ref.votes[e]):
                assert np.linalg.norm(a.p_C - b.p_C) <= 1e-4
            assert np.linalg.norm(fast.points_C[e] - ref.points_C[e]) <= 1e-4
        compared += 1
    assert compared >= 2


def test_learning_with_shared_memos_learns_the_same_model(small_dataset, squeezenet):
    """Per-record memos (forward passes, paths, filter scores, locations) shared between
    learners, as cross-validation's folds share them, change no model."""
    with GraspDataset.open(small_dataset) as ds:
        records = [ds[i] for i in ds.select(grasp_type="cuboid", split="single")]
    shared: dict = {}
    FeatureLearner(squeezenet, tracers=shared, workers=1).learn(records)  # fills the memos
    subset = records[1:]
    warm = FeatureLearner(squeezenet, tracers=shared, workers=1).learn(subset)
    cold = FeatureLearner(squeezenet, workers=1).learn(subset)
    assert warm.conv5 == cold.conv5 and warm.tree == cold.tree
    for e in EFFECTORS:
        assert warm.effectors[e].features == cold.effectors[e].features
        np.testing.assert_array_equal(warm.effectors[e].offsets_T, cold.effectors[e].offsets_T)
