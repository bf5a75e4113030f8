"""Shared fixtures: real Drake plants and renders, built once per test session."""

import os

import pytest

# Keep generated textures out of the user's cache and tests independent of it.
os.environ.setdefault(
    "DRAKE_HIERGRASP_CACHE",
    os.path.join(os.path.dirname(__file__), "..", ".pytest_cache", "drake_hiergrasp"),
)


@pytest.fixture(scope="session")
def default_scenario():
    from drake_hiergrasp.scene.scenario import load_scenario

    return load_scenario("default")


@pytest.fixture(scope="session")
def r2_plant():
    """A plant with R2 only (default neck pose), finalized, and its default context."""
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    from drake_hiergrasp.robot.r2 import R2Config, add_r2, set_default_r2_positions

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=0.002, discrete_contact_approximation="sap"), builder
    )
    r2 = add_r2(plant, R2Config())
    plant.Finalize()
    set_default_r2_positions(plant, r2, R2Config())
    assert isinstance(plant, MultibodyPlant)
    return plant, r2


@pytest.fixture(scope="session")
def default_views(default_scenario):
    """The default scene rendered by the head camera (one cuboid on the table)."""
    from drake_hiergrasp.sensing.views import render_scenario

    return render_scenario(default_scenario, out_dir=None, meshcat=False)


@pytest.fixture(scope="session")
def small_dataset(tmp_path_factory):
    """A small real dataset: 2 cylinders and 2 cuboids x 3 records, 4 clutter, 2 novel.

    Built without the realism changes (``without_realism``): the real-frame tests of
    ``predict`` (which frames the learned features fire on) were set on models learned from
    these renders, and the trial tests render the objects in the object sets' own (labels)
    style. The realism changes have their own tests (test_realism, test_depth_noise), and
    test_dataset generates with them."""
    from drake_hiergrasp.dataset.generate import generate, small_config, without_realism

    path = tmp_path_factory.mktemp("small_ds") / "small.h5"
    generate(without_realism(small_config()), path, progress=False)
    return path


@pytest.fixture(scope="session")
def squeezenet():
    import torch

    from drake_hiergrasp.perception.backbones import make_backbone

    torch.set_num_threads(2)
    return make_backbone("squeezenet1_1")


@pytest.fixture(scope="session")
def small_models(small_dataset, squeezenet, tmp_path_factory):
    """hier-feat models of both grasp types learned from the small dataset, saved to files:
    {type: path}."""
    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.learning import FeatureLearner
    from drake_hiergrasp.features.model_io import save_model

    out = tmp_path_factory.mktemp("models")
    paths = {}
    with GraspDataset.open(small_dataset) as ds:
        for t in ("cylinder", "cuboid"):
            records = [ds[i] for i in ds.select(grasp_type=t, split="single")]
            paths[t] = save_model(FeatureLearner(squeezenet).learn(records), out / f"{t}.npz")
    return paths


@pytest.fixture(scope="session")
def records(small_dataset):
    """The small dataset's single-object records by grasp type."""
    from drake_hiergrasp.dataset.store import GraspDataset

    with GraspDataset.open(small_dataset) as ds:
        return {
            t: [ds[i] for i in ds.select(grasp_type=t, split="single")]
            for t in ("cylinder", "cuboid")
        }


@pytest.fixture(scope="session")
def learner(squeezenet):
    """A learner that predicts from a single fired feature (``min_votes=1``)."""
    from drake_hiergrasp.features.learning import FeatureLearner
    from drake_hiergrasp.features.model import FeatureConfig

    return FeatureLearner(squeezenet, FeatureConfig(min_votes=1))


@pytest.fixture(scope="session")
def cylinder_model(learner, records):
    """The hier-feat model of the small dataset's cylinders."""
    return learner.learn(records["cylinder"])
