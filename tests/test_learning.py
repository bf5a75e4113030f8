"""Learning strategies (``features.learning``): the built-in five and one a user registers."""

import numpy as np
import pytest

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.errors import LearningError
from drake_hiergrasp.features.learning import (
    METHODS,
    STRATEGIES,
    FeatureLearner,
    HierFeat,
    LearningStrategy,
    register_strategy,
)
from drake_hiergrasp.features.model import EFFECTORS, FeatureConfig
from drake_hiergrasp.features.model_io import load_model, save_model
from drake_hiergrasp.features.prediction import predict


@pytest.fixture(scope="module")
def cuboids(small_dataset):
    with GraspDataset.open(small_dataset) as ds:
        return [ds[i] for i in ds.select(grasp_type="cuboid", split="single")]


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
