"""Where a feature is located in its gradient map (``features.tracing.LocateRule``): on a
rendered cuboid, gradient maps constructed so that the answer of each rule is known."""

import cv2
import numpy as np
import pytest

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.errors import LearningError
from drake_hiergrasp.features.model import FeatureConfig
from drake_hiergrasp.features.model_io import load_model, save_model
from drake_hiergrasp.features.tracing import (
    LocateRule,
    Tracer,
    locate_from_saliency,
    object_edges,
)
from drake_hiergrasp.perception.masked_cnn import perceive


@pytest.fixture(scope="module")
def cuboid(small_dataset, squeezenet):
    """A perceived cuboid record, its crop's raw object mask and the distance (crop
    pixels) of each crop pixel from the object's silhouette."""
    with GraspDataset.open(small_dataset) as ds:
        r = ds[ds.select(grasp_type="cuboid", split="single")[0]]
    p = perceive(r.frame, squeezenet)
    S = p.mask.shape[-1]
    raw = cv2.warpAffine(
        p.segmentation.raw_mask.astype(np.uint8), p.A_crop, (S, S), flags=cv2.INTER_NEAREST
    )
    inside = cv2.distanceTransform(raw, cv2.DIST_L2, 3)
    return p, raw > 0, inside


def _crop_uv(p, uv):
    return p.A_crop @ np.array([uv[0], uv[1], 1.0])


def _blob(shape, rc, sigma):
    rows, cols = np.mgrid[: shape[0], : shape[1]]
    return np.exp(-((rows - rc[0]) ** 2 + (cols - rc[1]) ** 2) / (2 * sigma**2)).astype(
        np.float32
    )


def test_edge_rule_puts_a_feature_on_the_silhouette(cuboid):
    """A gradient blob centred on the box's silhouette: the paper's mean lies inside the
    box (the in-mask half of the blob), the 'edge' rule on the silhouette's band."""
    p, raw, inside = cuboid
    # A silhouette pixel in the middle of the object's lowest row (the front face's
    # bottom edge, a straight line in the image).
    rows, cols = np.nonzero(raw)
    bottom = cols[rows == rows.max()]
    rc = (rows.max(), int(np.median(bottom)))
    s = _blob(raw.shape, rc, sigma=8.0)
    rule = LocateRule(by="edge", edge_px=3)
    mean = locate_from_saliency(s, p, 1.0, (0, 0))
    edge = locate_from_saliency(s, p, 1.0, (0, 0), rule=rule)
    d_mean = inside[tuple(np.round(_crop_uv(p, mean.uv)[::-1]).astype(int))]
    d_edge = inside[tuple(np.round(_crop_uv(p, edge.uv)[::-1]).astype(int))]
    assert d_edge <= rule.edge_px + 1.5, (d_edge, d_mean)
    assert d_mean > d_edge + 2, (d_edge, d_mean)
    edges = object_edges(p, rule)
    assert edges[rc] and not edges[tuple(np.argwhere(inside == inside.max())[0])]


def test_edge_rule_falls_back_to_the_mean_off_the_edges(cuboid):
    p, raw, inside = cuboid
    centre = tuple(np.argwhere(inside == inside.max())[0])
    s = _blob(raw.shape, centre, sigma=1.5)
    mean = locate_from_saliency(s, p, 1.0, (0, 0))
    edge = locate_from_saliency(s, p, 1.0, (0, 0), rule=LocateRule(by="edge"))
    np.testing.assert_allclose(edge.p_C, mean.p_C)


def test_peak_and_top_rules_follow_the_gradient_extremum(cuboid):
    """A broad plateau over the box and a sharp spike: 'peak' is the spike's point, 'top'
    is near it, the mean is pulled toward the plateau's middle."""
    p, raw, inside = cuboid
    s = raw.astype(np.float32) * 0.2
    rows, cols = np.nonzero(inside > 4)
    spike = (rows[0], cols[len(cols) // 2])  # near the top of the box
    s += 5.0 * _blob(raw.shape, spike, sigma=1.0)
    peak = locate_from_saliency(s, p, 1.0, (0, 0), rule=LocateRule(by="peak"))
    top = locate_from_saliency(s, p, 1.0, (0, 0), rule=LocateRule(by="top", top_fraction=0.01))
    mean = locate_from_saliency(s, p, 1.0, (0, 0))
    np.testing.assert_allclose(peak.p_C, p.points_C[spike], atol=1e-9)
    assert np.linalg.norm(_crop_uv(p, peak.uv) - spike[::-1]) < 0.5
    d_top = np.linalg.norm(top.p_C - p.points_C[spike])
    d_mean = np.linalg.norm(mean.p_C - p.points_C[spike])
    assert d_top < 0.01 < d_mean


def test_rules_through_the_tracer_and_model_files(cuboid, squeezenet, tmp_path, small_dataset):
    """The tracer locates with its rule (a different point than the paper's mean for the
    same feature), and a model file keeps the rule."""
    from drake_hiergrasp.features.learning import FeatureLearner

    p, _, _ = cuboid
    f5 = int(np.argmax(p.activations[squeezenet.role_indices[2]][0].amax((1, 2))))
    a = Tracer(squeezenet, p).trace((f5,))
    b = Tracer(squeezenet, p, rule=LocateRule(by="peak")).trace((f5,))
    assert a.p_C is not None and b.p_C is not None
    assert np.linalg.norm(a.p_C - b.p_C) > 1e-4
    # One tracer memoising both rules gives each rule's own location.
    both = Tracer(squeezenet, p, also=(LocateRule(by="peak"),))
    np.testing.assert_array_equal(both.trace((f5,)).p_C, a.p_C)
    both.use_rule(LocateRule(by="peak"))
    np.testing.assert_array_equal(both.trace((f5,)).p_C, b.p_C)
    with pytest.raises(LearningError, match="is not one of this tracer's rules"):
        both.use_rule(LocateRule(by="edge"))
    with GraspDataset.open(small_dataset) as ds:
        recs = [ds[i] for i in ds.select(grasp_type="cuboid", split="single")]
    cfg = FeatureConfig(min_votes=1, locate_by="edge", locate_top_fraction=0.1)
    model = FeatureLearner(squeezenet, cfg, workers=0).learn(recs)
    back = load_model(save_model(model, tmp_path / "cub.npz"))
    assert back.config.locate_by == "edge" and back.config.locate_top_fraction == 0.1
    assert back.config.locate_rule() == LocateRule(by="edge", top_fraction=0.1)


def test_bad_rules_are_refused():
    with pytest.raises(LearningError, match="locate_by 'middle' is not one of mean, peak"):
        LocateRule(by="middle")
    with pytest.raises(LearningError, match="locate_top_fraction must be in"):
        FeatureConfig(locate_by="top", locate_top_fraction=0.0).locate_rule()
