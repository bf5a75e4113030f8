"""Hierarchical features: tracing (fast path vs reference), learning, prediction, methods,
model files."""

import numpy as np
import pytest
import torch

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.features.learning import (
    EFFECTORS,
    METHODS,
    FeatureConfig,
    FeatureLearner,
    LearningError,
    _log_score,
    predict,
)
from drake_hiergrasp.features.model_io import ModelFileError, load_model, save_model
from drake_hiergrasp.features.tracing import Tracer, reference_trace
from drake_hiergrasp.perception.masked_cnn import perceive


@pytest.fixture(scope="module")
def records(small_dataset):
    with GraspDataset.open(small_dataset) as ds:
        return {
            t: [ds[i] for i in ds.select(grasp_type=t, split="single")]
            for t in ("cylinder", "cuboid")
        }


@pytest.fixture(scope="module")
def learner(squeezenet):
    return FeatureLearner(squeezenet, FeatureConfig(min_votes=1))


@pytest.fixture(scope="module")
def cylinder_model(learner, records):
    return learner.learn(records["cylinder"])


def test_fast_tracing_matches_the_reference_loop(squeezenet, records, cylinder_model):
    p = perceive(records["cylinder"][0].frame, squeezenet)
    tracer = Tracer(squeezenet, p)
    feats = [tuple(f) for e in EFFECTORS for f in cylinder_model.effectors[e].features[:3]]
    feats.append((cylinder_model.conv5[0],))
    for f in feats:
        fast, ref = tracer.trace(f), reference_trace(squeezenet, p, f)
        assert fast.unit == ref.unit and fast.response == pytest.approx(ref.response, rel=1e-5)
        assert (fast.p_C is None) == (ref.p_C is None)
        if fast.p_C is not None:
            np.testing.assert_allclose(fast.p_C, ref.p_C, atol=1e-6)


def test_log_of_zero_choice(squeezenet, records):
    """Zeros count as log(eps): a map of zeros scores n log(eps), and the top conv-5
    filters hardly change for eps from 1e-6 to 1e-1."""
    zeros = torch.zeros(2, 3, 3)
    mask = torch.ones(3, 3, dtype=torch.bool)
    np.testing.assert_allclose(_log_score(zeros, mask, 1e-3).numpy(), 9 * np.log(1e-3))
    tracers = [Tracer(squeezenet, perceive(r.frame, squeezenet)) for r in records["cuboid"]]
    tops = []
    for eps in (1e-6, 1e-3, 1e-1):
        learner = FeatureLearner(squeezenet, FeatureConfig(eps=eps))
        tops.append(set(learner.consistent_conv5(tracers, 5)))
    assert len(tops[0] & tops[1]) >= 4 and len(tops[1] & tops[2]) >= 3


def test_learned_tree_and_common_parent(cylinder_model):
    m = cylinder_model
    assert len(m.conv5) == 5 and m.method == "hier-feat" and m.object_type == "cylinder"
    for f5 in m.conv5:
        assert len(m.tree[str(f5)]) == 5
        for f4 in m.tree[str(f5)]:
            assert len(m.tree[f"{f5}/{f4}"]) == 5
    parents = {f[0] for e in EFFECTORS for f in m.effectors[e].features}
    assert len(parents) == 1  # all kept features share one conv-5 filter
    assert all(len(f) == 2 for f in m.effectors["hand_frame"].features)  # conv-4
    assert all(len(f) == 3 for f in m.effectors["thumb_tip"].features)  # conv-3
    for e in EFFECTORS:
        assert len(m.effectors[e].features) <= 15
        assert np.all(np.diff(m.effectors[e].variance) >= 0)  # lowest variance first


def test_prediction_on_a_demonstration_is_close(squeezenet, records, cylinder_model):
    r = records["cylinder"][0]
    pred = predict(cylinder_model, squeezenet, r.frame)
    truth = {"hand_frame": r.p_CH, "thumb_tip": r.p_CT, "index_tip": r.p_CI}
    for e in EFFECTORS:
        assert np.linalg.norm(pred.points_C[e] - truth[e]) < 0.05, e
        assert pred.votes[e] and all(v.response > 0 for v in pred.votes[e])
    W = pred.points_W(r.frame.X_WC)
    np.testing.assert_allclose(W["thumb_tip"], r.frame.X_WC.multiply(pred.points_C["thumb_tip"]))


@pytest.mark.parametrize("method", [m for m in METHODS if m != "hier-feat"])
def test_alternative_methods_learn_and_predict(learner, records, squeezenet, method):
    model = learner.learn(records["cuboid"], method)
    assert model.method == method
    pred = predict(model, squeezenet, records["cuboid"][1].frame)
    assert set(pred.points_C) == set(EFFECTORS)
    if method == "conv5-max":
        assert all(len(v) == 1 for v in pred.votes.values())
    if method in ("conv5-filter", "conv5-max"):
        assert all(f[0] == -5 for f in model.effectors["thumb_tip"].features)


def test_model_file_round_trip_and_errors(tmp_path, cylinder_model, squeezenet, records):
    path = save_model(cylinder_model, tmp_path / "cyl.npz")
    back = load_model(path, backbone="squeezenet1_1")
    np.testing.assert_array_equal(back.posture.p_GH, cylinder_model.posture.p_GH)
    frame = records["cylinder"][1].frame
    a, b = predict(cylinder_model, squeezenet, frame), predict(back, squeezenet, frame)
    for e in EFFECTORS:
        np.testing.assert_array_equal(a.points_C[e], b.points_C[e])
    with pytest.raises(FileExistsError):
        save_model(cylinder_model, path)
    with pytest.raises(ModelFileError, match="backbone 'squeezenet1_1', not 'vgg19'"):
        load_model(path, backbone="vgg19")
    cut = tmp_path / "cut.npz"
    cut.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ModelFileError, match="not a readable model file"):
        load_model(cut)
    with pytest.raises(ModelFileError, match="no model file"):
        load_model(tmp_path / "none.npz")


def test_learning_and_prediction_errors(learner, records, squeezenet, cylinder_model):
    with pytest.raises(LearningError, match="mix grasp types"):
        learner.learn(records["cylinder"][:2] + records["cuboid"][:2])
    with pytest.raises(LearningError, match="at least 3"):
        learner.learn(records["cylinder"][:2])
    with pytest.raises(LearningError, match="unknown method"):
        learner.learn(records["cylinder"], "magic")
    # A model whose conv-5 parent does not fire on this frame finds no grasp, and says so.
    frame = records["cylinder"][0].frame
    p = perceive(frame, squeezenet)
    a5 = p.activations[squeezenet.role_indices[2]][0]
    dead = int(torch.nonzero(a5.amax(dim=(1, 2)) == 0)[0])
    effectors = {}
    for e, em in cylinder_model.effectors.items():
        feats = [(dead, *f[1:]) for f in em.features]
        effectors[e] = type(em)(feats, em.offsets_T, em.variance)
    model = type(cylinder_model)(**{**cylinder_model.__dict__, "effectors": effectors})
    with pytest.raises(LearningError, match="too few features fired"):
        predict(model, squeezenet, perception=p)
