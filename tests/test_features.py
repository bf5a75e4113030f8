"""Hierarchical features: tracing (fast path vs reference), learning, prediction, methods,
model files."""

import numpy as np
import pytest
import torch

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.errors import LearningError
from drake_hiergrasp.features.learning import METHODS, FeatureLearner, _log_score
from drake_hiergrasp.features.model import EFFECTORS, FeatureConfig
from drake_hiergrasp.features.model_io import ModelFileError, load_model, save_model
from drake_hiergrasp.features.parallel import one_torch_thread
from drake_hiergrasp.features.prediction import predict
from drake_hiergrasp.features.tracing import Tracer, perceive_and_trace, reference_trace
from drake_hiergrasp.features.windowed import WindowedBackprop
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


@pytest.fixture
def one_thread():
    """Plain autograd passes are many small operations: with two threads on shared cores
    they can take seconds each."""
    with one_torch_thread():
        yield


def _autograd_grad(net, p, stage, seed, to=-1):
    """Plain autograd on the full crop: d <seed, out_stage> / d (image or stage ``to``)."""
    with torch.no_grad():
        x = p.x if to < 0 else net.forward_stages(p.x, p.mask, upto=to)[to]
    leaf = x.clone().requires_grad_(True)
    out = net.forward_stages(leaf, p.mask, start=to + 1, upto=stage)[stage]
    (g,) = torch.autograd.grad(out, leaf, grad_outputs=seed[None])
    return g[0]


def test_windowed_backprop_equals_autograd_on_the_full_crop(squeezenet, records, one_thread):
    """Back-propagating through receptive-field windows only gives autograd's gradient."""
    net = squeezenet
    p = perceive(records["cuboid"][0].frame, net)
    i3, i4, i5 = net.role_indices
    wb = WindowedBackprop(net, p.x, p.mask, i5, keep=(i3, i4, i5))
    for k in (i3, i4, i5):  # the kept forward pass is the perceiver's
        assert torch.equal(wb.activations[k], p.activations[k])
    rng = np.random.default_rng(1)
    for stage, to in ((i3, -1), (i4, -1), (i5, i4), (i4, 2)):
        a = p.activations[stage][0]
        C = a.shape[0]
        (r, c), _ = _top_unit(a.sum(0))
        for unit in ((r, c), (0, a.shape[2] - 1)):  # inside the mask, a corner
            filters = [int(f) for f in rng.choice(C, 2, replace=False)]
            g, box = wb.unit_grads(stage, filters, unit, to)
            for b, f in enumerate(filters):
                seed = torch.zeros(a.shape)
                seed[f, unit[0], unit[1]] = 1.0
                ref = _autograd_grad(net, p, stage, seed, to)
                full = torch.zeros(ref.shape)
                full[:, box[0] : box[1], box[2] : box[3]] = g[b]
                scale = max(float(ref.abs().max()), 1e-30)
                assert float((full - ref).abs().max()) <= 1e-5 * scale, (stage, to, unit, f)
    # A whole gradient map as the seed (conv-5 features are located through G4).
    a4 = p.activations[i4][0]
    seed = torch.zeros(a4.shape)
    seed[:, 3:8, 4:9] = torch.rand(a4.shape[0], 5, 5)
    g, box = wb.backward(i4, seed[None, :, 3:8, 4:9], (3, 8, 4, 9))
    ref = _autograd_grad(net, p, i4, seed)
    full = torch.zeros(ref.shape)
    full[:, box[0] : box[1], box[2] : box[3]] = g[0]
    assert float((full - ref).abs().max()) <= 1e-5 * float(ref.abs().max())


def _top_unit(m):
    flat = int(torch.argmax(m))
    return (flat // m.shape[-1], flat % m.shape[-1]), float(m.reshape(-1)[flat])


def test_fast_tracing_matches_the_reference_loop(squeezenet, records, cylinder_model, one_thread):
    """Same units, responses and 3D locations (to 0.01 mm) as full forward and backward
    passes, whether features are traced one by one or prefetched in batches."""
    p = perceive(records["cylinder"][0].frame, squeezenet)
    tracer, batched = Tracer(squeezenet, p), Tracer(squeezenet, p)
    feats = [tuple(f) for e in EFFECTORS for f in cylinder_model.effectors[e].features[:2]]
    f5 = cylinder_model.conv5[0]
    f4s = cylinder_model.tree[str(f5)]
    feats += [(f5,), (f5, f4s[0])] + [
        (f5, f4s[0], f3) for f3 in cylinder_model.tree[f"{f5}/{f4s[0]}"][:3]
    ]
    batched.prefetch([batched.path_end(f) for f in feats])
    assert batched._img  # the batches were memoised
    kept = perceive_and_trace(records["cylinder"][0].frame, squeezenet)  # one forward pass
    for f in feats:
        fast, pre, ref = tracer.trace(f), batched.trace(f), reference_trace(squeezenet, p, f)
        for loc in (fast, pre, kept.trace(f)):
            assert loc.unit == ref.unit and loc.response == pytest.approx(ref.response, rel=1e-5)
            assert (loc.p_C is None) == (ref.p_C is None)
            if loc.p_C is not None:
                np.testing.assert_allclose(loc.p_C, ref.p_C, atol=1e-5)
                np.testing.assert_allclose(loc.uv, ref.uv, atol=1e-3)
    # The saliency map itself (as figures show it) is autograd's.
    stage, f, unit, _ = tracer.path_end(feats[0])
    ref = _autograd_grad(squeezenet, p, stage, _one_hot(p.activations[stage][0], f, unit))
    np.testing.assert_allclose(
        tracer.saliency(stage, f, unit),
        ref.abs().sum(0).numpy(),
        rtol=0,
        atol=1e-5 * float(ref.abs().max()),
    )


def test_fast_tracing_to_an_early_layer_matches_autograd(
    squeezenet, records, cylinder_model, one_thread
):
    """locate_at='fire3': the windowed path equals the autograd fallback."""
    p = perceive(records["cylinder"][1].frame, squeezenet)
    fast, slow = Tracer(squeezenet, p, locate_at="fire3"), Tracer(squeezenet, p, locate_at="fire3")
    slow._windowed = False
    feats = [tuple(f) for e in EFFECTORS for f in cylinder_model.effectors[e].features[:2]]
    feats.append((cylinder_model.conv5[1],))
    fast.prefetch([fast.path_end(f) for f in feats])
    for f in feats:
        a, b = fast.trace(f), slow.trace(f)
        assert a.unit == b.unit and (a.p_C is None) == (b.p_C is None)
        if a.p_C is not None:
            np.testing.assert_allclose(a.p_C, b.p_C, atol=1e-5)


def _one_hot(a, f, unit):
    seed = torch.zeros(a.shape)
    seed[f, unit[0], unit[1]] = 1.0
    return seed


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
