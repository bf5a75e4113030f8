"""Tracing hierarchical features (``features.tracing``) and its windowed backward
(``features.windowed``): the fast path against autograd and the reference loop."""

import numpy as np
import pytest
import torch

from drake_hiergrasp.features.model import EFFECTORS
from drake_hiergrasp.features.parallel import one_torch_thread
from drake_hiergrasp.features.tracing import (
    CONSENSUS_OWN,
    Tracer,
    consensus_unit,
    perceive_and_trace,
    reference_trace,
)
from drake_hiergrasp.features.windowed import WindowedBackprop
from drake_hiergrasp.perception.masked_cnn import perceive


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


def test_consensus_unit_starts_the_path_where_the_models_filters_agree():
    """Parent filter 0 responds most at (0, 0), where the model's other conv-5 filters are
    silent (another object), and less at (3, 3), where they all respond (the object of the
    model's type): the paper's max starts the path at (0, 0), the consensus at (3, 3)."""
    a5 = torch.zeros(4, 5, 5)
    a5[0, 0, 0], a5[0, 3, 3] = 10.0, 6.0
    a5[1, 3, 3], a5[1, 3, 4] = 2.0, 1.0
    a5[2, 3, 3], a5[2, 0, 0] = 5.0, 0.5
    a5[3, 0, 0] = 9.0  # not one of the model's filters: it has no say
    assert consensus_unit(a5, 0, ()) == ((0, 0), 10.0)
    assert consensus_unit(a5, 0, (0, 1, 2)) == ((3, 3), 6.0)
    assert consensus_unit(a5, 0, (0,)) == ((0, 0), 10.0)  # alone, its own max
    assert consensus_unit(a5, 0, (0, 3)) == ((0, 0), 10.0)


def test_consensus_needs_every_one_of_the_models_filters():
    """At (0, 0) two of the model's three filters respond at their maximum and the third
    not at all (a distractor like part of the object); at (3, 3) all three respond, less
    strongly (the object). Their mean favours (0, 0) (0.67 x 10 against 0.7 x 6); their
    geometric mean, the agreement, favours (3, 3)."""
    a5 = torch.zeros(3, 5, 5)
    a5[0, 0, 0], a5[0, 3, 3] = 10.0, 6.0
    a5[1, 0, 0], a5[1, 3, 3] = 10.0, 5.0
    a5[2, 3, 3] = 5.0
    assert consensus_unit(a5, 0, (0, 1, 2)) == ((3, 3), 6.0)
    a5[2, 0, 0] = 5.0  # where all three respond most, the path starts there
    assert consensus_unit(a5, 0, (0, 1, 2)) == ((0, 0), 10.0)


def test_a_consensus_path_starts_where_its_parent_is_strong():
    """At (2, 2) the other filters agree fully but the parent gives 0.4 of its maximum
    (its children may not fire there): below ``CONSENSUS_OWN``, so the path starts at
    (0, 0), where the parent is strongest and the others respond a little, though the
    weighted response at (2, 2) would be higher (0.74 x 4 against 0.22 x 10)."""
    a5 = torch.zeros(3, 5, 5)
    a5[0, 0, 0], a5[0, 2, 2] = 10.0, 4.0
    a5[1, 0, 0], a5[1, 2, 2] = 1.0, 10.0
    a5[2, 0, 0], a5[2, 2, 2] = 1.0, 10.0
    assert CONSENSUS_OWN > 0.4
    assert consensus_unit(a5, 0, (0, 1, 2)) == ((0, 0), 10.0)


def test_a_consensus_path_is_memoised_apart_from_the_max_path(squeezenet, records, cylinder_model):
    """On a demonstration (one object) the consensus start agrees with the paper's max for
    the model's features, and asking for one does not change what the other returns."""
    p = perceive(records["cylinder"][0].frame, squeezenet)
    tracer = Tracer(squeezenet, p)
    consensus = tuple(cylinder_model.conv5)
    feats = [tuple(f) for e in EFFECTORS for f in cylinder_model.effectors[e].features]
    plain = [tracer.path_end(f) for f in feats]
    agreed = [tracer.path_end(f, consensus) for f in feats]
    assert [tracer.path_end(f) for f in feats] == plain
    same = sum(a == b for a, b in zip(plain, agreed))
    assert same >= 0.8 * len(feats), f"{same} of {len(feats)} paths start at the same unit"
    for stage, _f, unit, _v in agreed:
        mask = squeezenet.stage_mask(p.mask, stage, p.activations[stage].shape[-2:])[0, 0]
        assert mask[unit] > 0  # on the object
