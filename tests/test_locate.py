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
    footprint,
    locate_from_saliency,
    object_edges,
    snap_to_footprint,
)
from drake_hiergrasp.perception.masked_cnn import perceive


@pytest.fixture(scope="module")
def cuboid_record(small_dataset):
    with GraspDataset.open(small_dataset) as ds:
        return ds[ds.select(object_name="redtea_box", split="single")[0]]


@pytest.fixture(scope="module")
def cuboid(cuboid_record, squeezenet):
    """A perceived cuboid record (redtea_box), its crop's raw object mask and the distance
    (crop pixels) of each crop pixel from the object's silhouette."""
    p = perceive(cuboid_record.frame, squeezenet)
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
    return np.exp(-((rows - rc[0]) ** 2 + (cols - rc[1]) ** 2) / (2 * sigma**2)).astype(np.float32)


def test_edge_rule_puts_a_feature_on_the_silhouette(cuboid):
    """A gradient blob inside the box, 10 pixels above its lowest silhouette pixel: the
    'edge' rule's location is the weighted mean of the blob over the edge pixels only
    (silhouette and creases), and with the silhouette alone it lies nearer the silhouette
    than the paper's mean. The box's creases (where its top meets its front) lie well
    inside its silhouette."""
    p, raw, inside = cuboid
    rows, cols = np.nonzero(raw)
    rc = (rows.max() - 10, int(np.median(cols[rows == rows.max()])))
    s = _blob(raw.shape, rc, sigma=8.0)
    rule = LocateRule(by="edge")
    edges = object_edges(p, rule)
    edge = locate_from_saliency(s, p, 1.0, (0, 0), rule=rule)
    w = s * edges
    np.testing.assert_allclose(
        edge.p_C, np.tensordot(w, np.nan_to_num(p.points_C), 2) / w.sum(), atol=1e-9
    )
    assert inside[edges].max() > 10  # a crease inside the silhouette
    silhouette = LocateRule(by="edge", crease_deg=180.0)
    outline = locate_from_saliency(s, p, 1.0, (0, 0), rule=silhouette)
    mean = locate_from_saliency(s, p, 1.0, (0, 0))
    d_mean = inside[tuple(np.round(_crop_uv(p, mean.uv)[::-1]).astype(int))]
    d_sil = inside[tuple(np.round(_crop_uv(p, outline.uv)[::-1]).astype(int))]
    assert d_sil < d_mean - 1, (d_sil, d_mean)
    assert not object_edges(p, silhouette)[tuple(np.argwhere(inside == inside.max())[0])]


def _away_from_edges(p, inside, rule=None):
    """A crop pixel inside the object and at least 8 pixels from every edge pixel."""
    edges = object_edges(p, rule or LocateRule(by="edge"))
    far = cv2.distanceTransform((~edges).astype(np.uint8), cv2.DIST_L2, 3)
    return tuple(np.argwhere((far > 8) & (inside > 8))[0])


def test_edge_rule_falls_back_to_the_mean_off_the_edges(cuboid):
    p, raw, inside = cuboid
    centre = _away_from_edges(p, inside)
    s = _blob(raw.shape, centre, sigma=1.5) * (_blob(raw.shape, centre, 1.0) > 1e-4)
    mean = locate_from_saliency(s, p, 1.0, (0, 0))
    edge = locate_from_saliency(s, p, 1.0, (0, 0), rule=LocateRule(by="edge"))
    np.testing.assert_allclose(edge.p_C, mean.p_C)


def test_peak_and_top_rules_follow_the_gradient_extremum(cuboid):
    """A broad plateau over the box and a sharp spike: 'peak' is at the spike, 'top'
    is near it, the mean is pulled toward the plateau's middle."""
    p, raw, inside = cuboid
    s = raw.astype(np.float32) * 0.2
    spike = _away_from_edges(p, inside)
    s += 5.0 * _blob(raw.shape, spike, sigma=1.0)
    peak = locate_from_saliency(s, p, 1.0, (0, 0), rule=LocateRule(by="peak"))
    top = locate_from_saliency(s, p, 1.0, (0, 0), rule=LocateRule(by="top", top_fraction=0.01))
    mean = locate_from_saliency(s, p, 1.0, (0, 0))
    assert np.linalg.norm(_crop_uv(p, peak.uv) - spike[::-1]) <= 1.5
    d = {
        k: np.linalg.norm(q.p_C - p.points_C[spike])
        for k, q in {"peak": peak, "top": top, "mean": mean}.items()
    }
    assert d["peak"] < 0.003 and d["top"] < 0.005 and d["mean"] > 0.01, d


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


def test_footprint_is_the_box_and_corner_rules_snap_to_it(cuboid, cuboid_record):
    """The footprint of a rendered redtea_box (6.5 x 13.5 cm seen from above) has its
    sides; 'corner' moves a mid-box feature to a corner of it, 'outline' onto a side, both
    at the feature's height above the table."""
    p, raw, inside = cuboid
    fp = footprint(p)
    sides = np.linalg.norm(fp.corners - np.roll(fp.corners, -1, axis=0), axis=1)
    np.testing.assert_allclose(sorted(sides), [0.065, 0.065, 0.135, 0.135], atol=0.006)
    centre = tuple(np.argwhere(inside == inside.max())[0])
    s = _blob(raw.shape, centre, sigma=3.0)
    mean = locate_from_saliency(s, p, 1.0, (0, 0))
    corner = locate_from_saliency(s, p, 1.0, (0, 0), rule=LocateRule(by="corner"))
    outline = locate_from_saliency(s, p, 1.0, (0, 0), rule=LocateRule(by="outline"))
    up = fp.basis_C[:, 2]
    for q in (corner, outline):
        assert q.p_C @ up == pytest.approx(mean.p_C @ up, abs=1e-9)
    q = fp.basis_C.T @ corner.p_C
    assert np.min(np.linalg.norm(fp.corners - q[:2], axis=1)) < 1e-9
    # On a side: the distance to the nearest side's line is zero, not to a corner.
    q = (fp.basis_C.T @ outline.p_C)[:2]
    a, b = fp.corners, np.roll(fp.corners, -1, axis=0)
    ab, aq = b - a, q - a
    cross = np.abs(ab[:, 0] * aq[:, 1] - ab[:, 1] * aq[:, 0]) / np.linalg.norm(ab, axis=1)
    assert cross.min() < 1e-6 and np.min(np.linalg.norm(fp.corners - q, axis=1)) > 0.005
    # A point already on a corner stays there.
    on = fp.basis_C @ np.array([*fp.corners[0], 0.1])
    np.testing.assert_allclose(snap_to_footprint(on, fp, corner=True), on, atol=1e-12)


def test_bad_rules_are_refused():
    with pytest.raises(LearningError, match="locate_by 'middle' is not one of mean, peak"):
        LocateRule(by="middle")
    with pytest.raises(LearningError, match="locate_top_fraction must be in"):
        FeatureConfig(locate_by="top", locate_top_fraction=0.0).locate_rule()
