"""Predicting grasp points with a trained model (paper Section IV-C).

The model's kept features are traced on the new frame (``features.tracing``); each one that
fires votes for its end effector at its 3D position plus each of its stored grasp offsets
(turned from the table frame into the camera frame); the grasp point is the
response-weighted mean of the votes (``GraspModel.voting``: or the strongest feature's
alone), then moved onto the object's observed extent where the model learned how
(``features.anchoring``). Grasp points that fail the geometric checks (``features.plausibility``) are not
returned: ``NoGraspError`` says why.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drake_hiergrasp.errors import LearningError, NoGraspError
from drake_hiergrasp.features import parallel
from drake_hiergrasp.features.anchoring import anchor_perceived
from drake_hiergrasp.features.model import (
    GraspModel,
    GraspPrediction,
    Vote,
    check_backbone,
    table_rotation,
)
from drake_hiergrasp.features.plausibility import SanityConfig, object_points, sanity_check
from drake_hiergrasp.features.tracing import PARENT_UNITS, Tracer, perceive_and_trace
from drake_hiergrasp.perception.backbones import Backbone
from drake_hiergrasp.perception.masked_cnn import Perception
from drake_hiergrasp.sensing.frame import RgbdFrame


@dataclass(frozen=True)
class VoteRule:
    """How the fired features of one end effector make its grasp point."""

    keep: Callable[[list[Vote]], list[Vote]]
    """The fired features whose votes are averaged (response-weighted)."""
    min_votes: bool = True
    """Whether fewer fired features than ``FeatureConfig.min_votes`` mean no grasp (else
    one is enough)."""


def _strongest(votes: list[Vote]) -> list[Vote]:
    return [max(votes, key=lambda v: v.response)]


VOTE_RULES: dict[str, VoteRule] = {
    "mean": VoteRule(keep=list),
    "strongest": VoteRule(keep=_strongest, min_votes=False),
}
"""``GraspModel.voting`` → its rule."""


def _vote_rule(model: GraspModel) -> VoteRule:
    if model.voting not in VOTE_RULES:
        raise LearningError(
            f"the model's voting '{model.voting}' is unknown; use one of {tuple(VOTE_RULES)}"
        )
    return VOTE_RULES[model.voting]


def locate_votes(model: GraspModel, backbone: Backbone, tracer: Tracer) -> dict[str, list[Vote]]:
    """Traces the model's kept features on a perceived frame: per end effector, the
    features that fired, with their positions and grasp-point votes (camera frame). Runs
    with one torch thread, like ``FeatureLearner.learn`` (see there)."""
    with parallel.one_torch_thread():
        return _locate_votes(model, backbone, tracer)


def _locate_votes(model: GraspModel, backbone: Backbone, tracer: Tracer) -> dict[str, list[Vote]]:
    check_backbone(model, backbone)
    R_CT = table_rotation(tracer.p)
    consensus = parent_consensus(model, tracer.p.segmentation.one_object)
    tracer.prefetch(
        [
            tracer.feature_end(tuple(f), consensus)
            for em in model.effectors.values()
            for f in em.features
        ]
    )
    votes = {}
    for e, em in model.effectors.items():
        found = []
        for f, offs in zip(em.features, em.offsets_T):
            loc = tracer.locate_end(tracer.feature_end(tuple(f), consensus))
            if loc.p_C is None or loc.response <= 0:
                continue
            ok = np.isfinite(offs[:, 0])
            found.append(
                Vote(tuple(f), loc.response, loc.p_C, loc.p_C + (R_CT @ offs[ok].T).T, loc.uv)
            )
        votes[e] = found
    return votes


def parent_consensus(model: GraspModel, one_object: bool = False) -> tuple[int, ...]:
    """The conv-5 filters whose agreement places the model's paths' parents
    (``FeatureConfig.parent_unit``), or none (each parent at its own max unit): for 'max',
    and where the perceived mask is known to hold one object (``one_object``:
    ``Segmentation.one_object``), as the demonstrations did."""
    rule = model.config.parent_unit
    if rule not in PARENT_UNITS:
        raise LearningError(
            f"the model's parent_unit '{rule}' is unknown; use one of {PARENT_UNITS}"
        )
    if rule == "max" or one_object:
        return ()
    return tuple(int(f) for f in model.conv5)


def grasp_points(model: GraspModel, votes: dict[str, list[Vote]]) -> dict[str, np.ndarray]:
    """Response-weighted mean of the votes per end effector (of the strongest feature's
    alone for ``voting="strongest"``). Raises ``NoGraspError`` when too few features
    fired."""
    rule = _vote_rule(model)
    points = {}
    for e, em in model.effectors.items():
        found = votes.get(e, [])
        needed = max(1, min(model.config.min_votes, len(em.features))) if rule.min_votes else 1
        if len(found) < needed:
            raise NoGraspError(
                f"too few features fired for the {e.replace('_', ' ')}: {len(found)} of "
                f"{len(em.features)} (need {model.config.min_votes}); the object may not "
                f"be a {model.object_type}, or it is hidden"
            )
        found = rule.keep(found)
        w = np.concatenate([np.full(len(v.votes_C), v.response) for v in found])
        allv = np.concatenate([v.votes_C for v in found])
        points[e] = (allv * w[:, None]).sum(0) / w.sum()
    return points


def conv5_score(model: GraspModel, backbone: Backbone, perception: Perception) -> float:
    """How strongly the model's conv-5 filters respond on a perceived object: the mean over
    ``model.conv5`` of each filter's max in-mask response divided by its mean on the
    demonstrations (``conv5_reference``; the raw response for older models). Near 1 on
    objects like the demonstrated ones; comparable between models of different types."""
    check_backbone(model, backbone)
    a = perception.activations[backbone.role_indices[2]][0]
    ref = model.conv5_reference or [1.0] * len(model.conv5)
    return float(np.mean([float(a[f].max()) / max(r, 1e-9) for f, r in zip(model.conv5, ref)]))


def predict(
    model: GraspModel,
    backbone: Backbone,
    frame: RgbdFrame | None = None,
    perception: Perception | None = None,
    tracer: Tracer | None = None,
    segmentation=None,
    sanity: SanityConfig | None = None,
) -> GraspPrediction:
    """Grasp points for a new frame: trace the kept features, vote, weighted mean.

    ``segmentation`` (optional) is the table and object mask to use (for example one
    object of ``segment_object(frame, target=...)``); by default everything on the table.
    Grasp points that fail ``plausibility.sanity_check`` (a tip below the table, or far
    from every object point) raise ``NoGraspError`` with the reason, as do too few fired
    features. Runs with one torch thread, like ``FeatureLearner.learn`` (see there)."""
    check_backbone(model, backbone)
    with parallel.one_torch_thread():
        if tracer is None and perception is None:
            tracer = perceive_and_trace(
                frame,
                backbone,
                model.perception,
                model.config.locate_at,
                segmentation,
                rule=model.config.locate_rule(),
            )
        elif tracer is None:
            tracer = Tracer(
                backbone, perception, model.config.locate_at, rule=model.config.locate_rule()
            )
        votes = locate_votes(model, backbone, tracer)
    points = grasp_points(model, votes)
    shift = None
    if model.anchors is not None:
        anchored = anchor_perceived(points, tracer.p, model.anchors)
        points, shift = anchored.points_C, anchored.shift_C
    seg = tracer.p.segmentation
    f = tracer.p.frame
    pts = object_points(f.depth, f.K, seg.raw_mask)
    view = (f.depth, f.K, seg.raw_mask)
    reason = sanity_check(points, seg.plane_C, pts, sanity, view)
    if reason is not None:
        raise NoGraspError(f"no grasp: {reason}")
    keep = _vote_rule(model).keep  # the votes that made the points
    votes = {e: keep(v) for e, v in votes.items() if v}
    return GraspPrediction(points, votes, tracer.p, shift)
