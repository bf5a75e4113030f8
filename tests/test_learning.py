"""Learning (``features.learning``): the feature tree and its log scores, the paper's five
methods as strategies, one a user registers, and the errors."""

import numpy as np
import pytest
import torch

from drake_hiergrasp.errors import LearningError
from drake_hiergrasp.features.learning import (
    METHODS,
    STRATEGIES,
    FeatureLearner,
    HierFeat,
    LearningStrategy,
    _log_score,
    register_strategy,
)
from drake_hiergrasp.features.model import EFFECTORS, FeatureConfig
from drake_hiergrasp.features.model_io import load_model, save_model
from drake_hiergrasp.features.prediction import predict
from drake_hiergrasp.features.tracing import Tracer
from drake_hiergrasp.perception.masked_cnn import perceive


@pytest.fixture(scope="module")
def cuboids(records):
    return records["cuboid"]


class FewTips(HierFeat):
    """hier-feat keeping only 3 features per end effector."""

    name = "test-hier-feat-3"

    def kept(self, config: FeatureConfig) -> int:
        return 3


@pytest.fixture
def few_tips():
    strategy = register_strategy(FewTips())
    yield strategy
    del STRATEGIES[strategy.name]


def test_the_papers_five_methods_are_registered():
    assert METHODS == ("hier-feat", "baseline", "indv-filter", "conv5-filter", "conv5-max")
    assert set(METHODS) <= set(STRATEGIES)
    assert {m: STRATEGIES[m].voting for m in METHODS} == {
        "hier-feat": "mean",
        "baseline": "mean",
        "indv-filter": "mean",
        "conv5-filter": "mean",
        "conv5-max": "strongest",
    }


def test_a_registered_strategy_learns_predicts_and_loads(few_tips, cuboids, squeezenet, tmp_path):
    tracers = {}  # shared: the two models see the same forward passes
    learner = FeatureLearner(squeezenet, FeatureConfig(min_votes=1), tracers=tracers)
    full = learner.learn(cuboids, "hier-feat")
    mine = learner.learn(cuboids, few_tips.name)
    assert mine.method == few_tips.name and mine.voting == "mean"
    # The same tree, and the parent rule: fewer features, one conv-5 parent, lowest
    # variance first.
    assert mine.conv5 == full.conv5 and mine.tree == full.tree
    parents = {f[0] for e in EFFECTORS for f in mine.effectors[e].features}
    assert len(parents) == 1
    for e in EFFECTORS:
        assert 1 <= len(mine.effectors[e].features) <= 3
        assert np.all(np.diff(mine.effectors[e].variance) >= 0)
    back = load_model(save_model(mine, tmp_path / "mine.npz"))
    assert back.method == few_tips.name
    a, b = predict(mine, squeezenet, cuboids[0].frame), predict(back, squeezenet, cuboids[0].frame)
    for e in EFFECTORS:
        np.testing.assert_array_equal(a.points_C[e], b.points_C[e])


def test_strategy_registry_refuses_unknown_and_duplicate_names(cuboids, squeezenet):
    with pytest.raises(LearningError, match="unknown method 'nope'; choose from .*hier-feat"):
        FeatureLearner(squeezenet).learn(cuboids, "nope")
    with pytest.raises(LearningError, match="registered already"):
        register_strategy(HierFeat())
    assert isinstance(STRATEGIES["hier-feat"], HierFeat)

    class Nameless(LearningStrategy):
        pass

    with pytest.raises(LearningError, match="has no name"):
        register_strategy(Nameless())

    class Odd(LearningStrategy):
        name = "test-odd"
        voting = "median"

    with pytest.raises(LearningError, match="voting 'median' is unknown"):
        register_strategy(Odd())
    assert "test-odd" not in STRATEGIES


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
