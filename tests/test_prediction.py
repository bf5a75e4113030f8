"""Prediction (``features.prediction``): grasp points from a learned model's votes."""

import dataclasses

import numpy as np
import pytest

from drake_hiergrasp.errors import LearningError
from drake_hiergrasp.features.model import EFFECTORS
from drake_hiergrasp.features.prediction import predict


def test_prediction_on_a_demonstration_is_close(squeezenet, records, cylinder_model):
    r = records["cylinder"][0]
    pred = predict(cylinder_model, squeezenet, r.frame)
    truth = {"hand_frame": r.p_CH, "thumb_tip": r.p_CT, "index_tip": r.p_CI}
    for e in EFFECTORS:
        assert np.linalg.norm(pred.points_C[e] - truth[e]) < 0.05, e
        assert pred.votes[e] and all(v.response > 0 for v in pred.votes[e])
    W = pred.points_W(r.frame.X_WC)
    np.testing.assert_allclose(W["thumb_tip"], r.frame.X_WC.multiply(pred.points_C["thumb_tip"]))


def test_a_model_with_an_unknown_parent_unit_is_refused(squeezenet, records, cylinder_model):
    model = dataclasses.replace(
        cylinder_model, config=dataclasses.replace(cylinder_model.config, parent_unit="median")
    )
    with pytest.raises(LearningError, match="parent_unit 'median' is unknown"):
        predict(model, squeezenet, records["cylinder"][0].frame)


def test_on_one_objects_mask_the_consensus_parent_is_the_papers_max(
    squeezenet, records, cylinder_model
):
    """A demonstration's mask holds one object, so the consensus rule starts every path at
    its parent's max, as the paper (and learning) do: the same grasp points."""
    paper = dataclasses.replace(
        cylinder_model, config=dataclasses.replace(cylinder_model.config, parent_unit="max")
    )
    r = records["cylinder"][0]
    a = predict(cylinder_model, squeezenet, r.frame)
    assert a.perception.segmentation.one_object
    b = predict(paper, squeezenet, r.frame).points_C
    for e in EFFECTORS:
        np.testing.assert_array_equal(a.points_C[e], b[e])
