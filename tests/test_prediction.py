"""Prediction (``features.prediction``): grasp points from a learned model's votes."""

import numpy as np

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
