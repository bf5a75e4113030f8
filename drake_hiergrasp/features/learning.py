"""Learning hierarchical CNN features from demonstrations, and predicting grasp points.

Paper Section IV: consistent conv-5 filters (top N5 by summed log responses over the
demonstrations), their conv-4 children by the gradient of the single max conv-5 unit (top
N4 by summed log gradients), conv-3 children the same way (top N3): a tree of feature
tuples (f5, f4, f3). Each feature is located in 3D in every demonstration; its offsets to
the demonstrated end effectors are grasp offsets. Per end effector (hand frame ← conv-4
features; thumb and index tips ← conv-3 features) the N lowest-variance features sharing
one conv-5 parent are kept. At test time the kept features are traced on the new frame and
vote (feature position + each stored offset); the grasp point is the response-weighted mean.

Zeros and logs: about 40 % of in-mask conv-5 units are exactly zero, so filters are ranked by
``log(a + eps)`` over the in-mask units (eps = 1e-3; the top filters are stable from 1e-6 to
0.1, DESIGN.md), and gradients, which can be negative, by ``log(max(g, 0) / max(G) + eps)``
per back-propagation (normalised by the largest gradient of that pass).

Offsets are expressed in the table frame T of each frame (z up the table's normal, x the
camera's viewing direction along the table), so a model carries over to other camera poses.

Methods (paper Table II): ``hier-feat`` (this), ``baseline`` (the same tree's lowest filters
alone, located by their own max unit, no parent constraint), ``indv-filter`` (consistent
individual filters per layer), ``conv5-filter`` (individual conv-5 filters only) and
``conv5-max`` (the top five conv-5 filters; the one with the largest response decides).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from drake_hiergrasp.errors import LearningError
from drake_hiergrasp.features import parallel
from drake_hiergrasp.features.plausibility import SanityConfig, object_points, sanity_check
from drake_hiergrasp.features.tracing import Tracer, perceive_and_trace
from drake_hiergrasp.perception.backbones import Backbone
from drake_hiergrasp.perception.masked_cnn import Perception, PerceptionConfig, perceive
from drake_hiergrasp.sensing.rgbd import RgbdFrame

EFFECTORS = ("hand_frame", "thumb_tip", "index_tip")
METHODS = ("hier-feat", "baseline", "indv-filter", "conv5-filter", "conv5-max")
# Which layer's features each end effector is associated with (paper Section IV-B).
EFFECTOR_LEVEL = {"hand_frame": 4, "thumb_tip": 3, "index_tip": 3}


class NoGraspError(LearningError):
    """Prediction ran but found no grasp it can stand by (too few features fired, or the
    grasp points fail the geometric checks); the message says why."""


@dataclass
class FeatureConfig:
    """Parameters of feature learning (paper defaults)."""

    n5: int = 5
    n4: int = 5
    n3: int = 5
    n: int = 15
    """Features kept per end effector."""
    eps: float = 1e-3
    """Added inside the logs (see the module docstring)."""
    min_located_fraction: float = 0.5
    """A feature must be located in this fraction of the demonstrations to be kept."""
    min_votes: int = 2
    """Fewer located features than this at test time: no grasp (say so, do not guess).
    Chosen on the real-frame benchmark's development sources (see the README)."""
    min_records: int = 3
    locate_at: str = "image"
    """Where a feature's single path ends: 'image' (the paper) or an early layer's name
    (its units' receptive-field centres carry the gradient weights; cheaper)."""


@dataclass
class EffectorModel:
    """Kept features of one end effector and their per-demonstration grasp offsets."""

    features: list[tuple[int, ...]]
    """Feature keys: (f5,), (f5, f4), (f5, f4, f3), or ('L', layer, filter) for individual
    filters (encoded as (-layer, filter))."""
    offsets_T: np.ndarray
    """(F, R, 3) offsets feature → end effector in the table frame (NaN: not located)."""
    variance: np.ndarray
    """(F,) mean squared deviation of the offsets (m^2)."""


@dataclass
class GraspModel:
    """A trained model for one grasp type."""

    method: str
    object_type: str
    backbone: str
    roles: tuple[str, str, str]
    config: FeatureConfig
    conv5: list[int]
    tree: dict[str, list[int]]
    """'f5' → its conv-4 children; 'f5/f4' → its conv-3 children."""
    effectors: dict[str, EffectorModel]
    training_records: list[str] = field(default_factory=list)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    posture: HandPosture | None = None
    """How the demonstrations held the hand (for the robot's pre-shape), or None."""
    conv5_reference: list[float] | None = None
    """Mean over the demonstrations of each ``conv5`` filter's max in-mask response (the
    scale of ``conv5_score``); None in models saved before it existed."""


@dataclass
class HandPosture:
    """The demonstrations' hand, summarised for pre-shaping a robot hand.

    ``R_GH`` is the mean hand orientation in the grasp frame G of the thumb and index tips
    (``grasp_frame``), so that at test time the predicted tips give the hand's orientation;
    ``q_hand`` is the mean of each hand joint (``drake_hiergrasp.robot.r2.HAND_JOINTS``).
    """

    R_GH: np.ndarray
    q_hand: np.ndarray
    p_GH: np.ndarray | None = None
    """Mean position of the hand frame's origin in G, from the midpoint of the tips (m);
    None in models saved before it existed."""


def grasp_frame(p_T: np.ndarray, p_I: np.ndarray, up: np.ndarray) -> np.ndarray:
    """R of the grasp frame G: x from the thumb tip to the index tip, made horizontal
    (perpendicular to ``up``), z up, y = z × x."""
    up = up / np.linalg.norm(up)
    x = (p_I - p_T) - ((p_I - p_T) @ up) * up
    n = np.linalg.norm(x)
    if n < 1e-6:
        raise LearningError("thumb and index tips coincide: the grasp frame is undefined")
    x /= n
    return np.stack([x, np.cross(up, x), up], axis=1)


def mean_rotation(Rs: Sequence[np.ndarray]) -> np.ndarray:
    """Chordal L2 mean of rotation matrices (projection of their mean onto SO(3))."""
    U, _, Vt = np.linalg.svd(np.mean(Rs, axis=0))
    D = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
    return U @ D @ Vt


def hand_posture(records: Sequence, R_CT: Sequence[np.ndarray]) -> HandPosture | None:
    """The mean demonstrated hand (None when the records carry no R2 hand pose)."""
    from drake_hiergrasp.robot.r2 import HAND_FRAME, HAND_JOINTS

    R_GH, q, p_GH = [], [], []
    for r, R in zip(records, R_CT):
        if HAND_FRAME not in r.X_CF or not set(HAND_JOINTS) <= set(r.joint_names):
            return None
        R_CG = grasp_frame(r.p_CT, r.p_CI, R[:, 2])
        R_GH.append(R_CG.T @ np.asarray(r.X_CF[HAND_FRAME])[:3, :3])
        p_GH.append(R_CG.T @ (np.asarray(r.p_CH) - (np.asarray(r.p_CT) + r.p_CI) / 2))
        by_name = dict(zip(r.joint_names, r.q))
        q.append([by_name[n] for n in HAND_JOINTS])
    return HandPosture(mean_rotation(R_GH), np.mean(q, axis=0), np.mean(p_GH, axis=0))


@dataclass
class Vote:
    feature: tuple[int, ...]
    response: float
    p_C: np.ndarray
    """Feature position (camera frame)."""
    votes_C: np.ndarray
    """(R, 3) grasp-point votes, one per stored offset."""
    uv: np.ndarray | None = None


@dataclass
class GraspPrediction:
    """Grasp points of one frame (camera frame C; world W via the frame's X_WC)."""

    points_C: dict[str, np.ndarray]
    votes: dict[str, list[Vote]]
    perception: Perception | None = None

    def points_W(self, X_WC) -> dict[str, np.ndarray]:
        return {k: X_WC.multiply(v) for k, v in self.points_C.items()}


def table_rotation(perception: Perception) -> np.ndarray:
    """R_CT: the table frame T in the camera frame (z = table normal, x = view along it)."""
    up = perception.segmentation.up_C
    x = np.array([0.0, 0.0, 1.0]) - up[2] * up
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(up, x), up], axis=1)


def _mask_at(backbone: Backbone, p: Perception, stage: int) -> torch.Tensor:
    a = p.activations[stage]
    return backbone.stage_mask(p.mask, stage, a.shape[-2:])[0, 0] > 0


def _log_score(values: torch.Tensor, mask: torch.Tensor, eps: float) -> torch.Tensor:
    """Σ over in-mask units of log(v + eps), per channel: (C,)."""
    v = values[:, mask]
    return torch.log(v.clamp(min=0) + eps).sum(1)


def _grad_score(g: torch.Tensor, mask: torch.Tensor, eps: float) -> torch.Tensor | None:
    gmax = g[:, mask].max()
    if gmax <= 0:
        return None
    return torch.log((g[:, mask].clamp(min=0) / gmax) + eps).sum(1)


def _top(scores: torch.Tensor, k: int, exclude: Sequence[int] = ()) -> list[int]:
    s = scores.clone()
    for e in exclude:
        s[e] = -np.inf
    return [int(i) for i in torch.argsort(s, descending=True)[:k]]


class FeatureLearner:
    """Learns a ``GraspModel`` from demonstrations (records of one grasp type).

    ``tracers`` memoises each record's forward pass and traced paths by record id; pass
    the same dict to share them between cross-validation folds. ``workers``: processes for
    the per-record work (perceiving, locating features; ``parallel.default_workers()``
    when None, 1 for none); results are the same either way.
    """

    def __init__(
        self,
        backbone: Backbone,
        config: FeatureConfig | None = None,
        perception_config: PerceptionConfig | None = None,
        tracers: dict | None = None,
        workers: int | None = None,
    ):
        self.net = backbone
        self.config = config or FeatureConfig()
        self.perception_config = perception_config or PerceptionConfig()
        self.tracers = tracers if tracers is not None else {}
        self.workers = parallel.default_workers() if workers is None else workers

    def tracer(self, record) -> Tracer:
        key = record.record_id
        if key not in self.tracers:
            p = perceive(record.frame, self.net, self.perception_config)
            self.tracers[key] = Tracer(self.net, p, locate_at=self.config.locate_at)
        return self.tracers[key]

    def _perceive_all(self, records: list, progress: Callable | None) -> list[Tracer]:
        """Tracers of all records; the records not memoised are perceived in the workers."""
        todo = list({r.record_id: r for r in records if r.record_id not in self.tracers}.values())

        def work(r):  # in a worker: the frame is not sent back (the parent has it)
            return dataclasses.replace(
                perceive(r.frame, self.net, self.perception_config), frame=None
            )

        results = parallel.Sized(parallel.fork_imap(work, todo, self.workers), len(todo))
        for i, p in progress(results) if progress else results:
            p.frame = todo[i].frame
            self.tracers[todo[i].record_id] = Tracer(self.net, p, locate_at=self.config.locate_at)
        return [self.tracer(r) for r in records]

    def _prefetch_all(self, tracers: list[Tracer], feats: list[tuple]) -> None:
        """Locates ``feats`` in every tracer (memoised), the tracers spread over the workers."""
        jobs = []
        for t in dict.fromkeys(tracers):
            ends = t.pending([t.feature_end(f) for f in feats])
            if ends:
                jobs.append((t, ends))

        def work(job):
            t, ends = job
            new = t.prefetch(ends)  # the new memo entries
            t.release()  # its kept forward pass is large; the results stay memoised
            return new

        for i, new in parallel.fork_imap(work, jobs, self.workers):
            jobs[i][0]._img.update(new)

    # -- the tree -----------------------------------------------------------------------
    def consistent_conv5(self, tracers: list[Tracer], k: int) -> list[int]:
        i5, cfg = self.net.role_indices[2], self.config
        total = None
        for t in tracers:
            s = t.memo(
                ("log", i5, cfg.eps), _log_score, t.a[i5][0], _mask_at(self.net, t.p, i5), cfg.eps
            )
            total = s if total is None else total + s
        return _top(total, k)

    def children4(self, tracers: list[Tracer], f5: int) -> list[int]:
        i4, cfg = self.net.role_indices[1], self.config
        total = None
        for t in tracers:
            s = t.memo(
                ("g4", f5, cfg.eps), _grad_score, t.grad4(f5), _mask_at(self.net, t.p, i4), cfg.eps
            )
            if s is not None:
                total = s if total is None else total + s
        return [] if total is None else _top(total, self.config.n4)

    def children3(self, tracers: list[Tracer], f5: int, f4: int) -> list[int]:
        i3, cfg = self.net.role_indices[0], self.config
        total = None
        for t in tracers:
            s = t.memo(
                ("g3", f5, f4, cfg.eps),
                _grad_score,
                t.grad3(f5, f4),
                _mask_at(self.net, t.p, i3),
                cfg.eps,
            )
            if s is not None:
                total = s if total is None else total + s
        return [] if total is None else _top(total, self.config.n3)

    def consistent_layer_filters(self, tracers: list[Tracer], stage: int, k: int) -> list[int]:
        cfg, total = self.config, None
        for t in tracers:
            s = t.memo(
                ("log", stage, cfg.eps),
                _log_score,
                t.a[stage][0],
                _mask_at(self.net, t.p, stage),
                cfg.eps,
            )
            total = s if total is None else total + s
        return _top(total, k)

    # -- learning -----------------------------------------------------------------------
    def learn(
        self, records: list, method: str = "hier-feat", progress: Callable | None = None
    ) -> GraspModel:
        """Learns from ``records`` (all of one grasp type).

        Runs with one torch thread per process (the caller's setting is restored after):
        the work is many small tensor operations, which two threads do no faster, and
        much slower when the cores are shared with other jobs; records are spread over
        ``workers`` processes instead (``parallel``)."""
        with parallel.one_torch_thread():
            return self._learn(records, method, progress)

    def _learn(self, records: list, method: str, progress: Callable | None) -> GraspModel:
        if method not in METHODS:
            raise LearningError(f"unknown method '{method}'; choose from {METHODS}")
        cfg = self.config
        if len(records) < cfg.min_records:
            raise LearningError(
                f"need at least {cfg.min_records} demonstrations, got {len(records)}"
            )
        types = {r.object_type for r in records}
        if len(types) != 1:
            raise LearningError(
                f"demonstrations mix grasp types {sorted(types)}; learn one model per type"
            )
        tracers = self._perceive_all(records, progress)
        R_CT = [table_rotation(t.p) for t in tracers]
        i3, i4, i5 = self.net.role_indices

        conv5 = self.consistent_conv5(tracers, cfg.n5)
        tree: dict[str, list[int]] = {}
        candidates: dict[str, list[tuple]] = {e: [] for e in EFFECTORS}
        if method in ("hier-feat", "baseline"):
            for f5 in conv5:
                tree[str(f5)] = self.children4(tracers, f5)
                for f4 in tree[str(f5)]:
                    tree[f"{f5}/{f4}"] = self.children3(tracers, f5, f4)
            if method == "hier-feat":
                conv4_feats = [(f5, f4) for f5 in conv5 for f4 in tree[str(f5)]]
                conv3_feats = [
                    (f5, f4, f3)
                    for f5 in conv5
                    for f4 in tree[str(f5)]
                    for f3 in tree[f"{f5}/{f4}"]
                ]
            else:  # the same tree's lowest filters, each on its own
                conv4_feats = sorted({(-4, f4) for f5 in conv5 for f4 in tree[str(f5)]})
                conv3_feats = sorted(
                    {(-3, f3) for f5 in conv5 for f4 in tree[str(f5)] for f3 in tree[f"{f5}/{f4}"]}
                )
        elif method == "indv-filter":
            n4 = cfg.n5 * cfg.n4
            conv4_feats = [(-4, f) for f in self.consistent_layer_filters(tracers, i4, n4)]
            conv3_feats = [(-3, f) for f in self.consistent_layer_filters(tracers, i3, n4 * cfg.n3)]
        else:  # conv5-filter, conv5-max
            k = cfg.n5 if method == "conv5-max" else cfg.n5 * cfg.n4
            conv5 = self.consistent_conv5(tracers, k)
            conv4_feats = conv3_feats = [(-5, f) for f in conv5]
        candidates["hand_frame"] = conv4_feats
        candidates["thumb_tip"] = candidates["index_tip"] = conv3_feats

        # Locate every candidate feature in every demonstration.
        all_feats = sorted(set(conv4_feats) | set(conv3_feats))
        self._prefetch_all(tracers, all_feats)
        positions = {f: [t.locate_end(t.feature_end(f)) for t in tracers] for f in all_feats}
        targets = {
            "hand_frame": [r.p_CH for r in records],
            "thumb_tip": [r.p_CT for r in records],
            "index_tip": [r.p_CI for r in records],
        }
        effector_stats = {}
        for e in EFFECTORS:
            feats = candidates[e]
            offs = np.full((len(feats), len(records), 3), np.nan)
            for i, f in enumerate(feats):
                for r, loc in enumerate(positions[f]):
                    if loc.p_C is not None:
                        offs[i, r] = R_CT[r].T @ (targets[e][r] - loc.p_C)
            effector_stats[e] = (feats, offs, _variances(offs, cfg.min_located_fraction))

        effectors = self._select(method, effector_stats, conv5)
        return GraspModel(
            method=method,
            object_type=records[0].object_type,
            backbone=self.net.name,
            roles=tuple(self.net.roles),
            config=cfg,
            conv5=conv5,
            tree=tree,
            effectors=effectors,
            training_records=[r.record_id for r in records],
            perception=self.perception_config,
            posture=hand_posture(records, R_CT),
            conv5_reference=[float(np.mean([t.conv5_max(f)[1] for t in tracers])) for f in conv5],
        )

    def _select(self, method, stats, conv5) -> dict[str, EffectorModel]:
        n = self.config.n if method != "conv5-max" else self.config.n5
        if method != "hier-feat":
            out = {}
            for e, (feats, offs, var) in stats.items():
                order = [i for i in np.argsort(var) if np.isfinite(var[i])][:n]
                out[e] = EffectorModel([feats[i] for i in order], offs[order], var[order])
            return out
        # One conv-5 parent for all end effectors: the one whose N best features per
        # end effector have the lowest mean variance.
        best, best_cost = None, np.inf
        for f5 in conv5:
            cost = 0.0
            for _e, (feats, _offs, var) in stats.items():
                idx = [i for i, f in enumerate(feats) if f[0] == f5 and np.isfinite(var[i])]
                if not idx:
                    cost = np.inf
                    break
                cost += float(np.mean(np.sort(var[idx])[:n]))
            if cost < best_cost:
                best, best_cost = f5, cost
        if best is None:
            raise LearningError(
                "no conv-5 filter has features located in enough "
                "demonstrations; check the demonstrations' depth and masks"
            )
        out = {}
        for e, (feats, offs, var) in stats.items():
            idx = [i for i, f in enumerate(feats) if f[0] == best and np.isfinite(var[i])]
            idx = sorted(idx, key=lambda i: var[i])[:n]
            out[e] = EffectorModel([feats[i] for i in idx], offs[idx], var[idx])
        return out


def _variances(offs: np.ndarray, min_fraction: float) -> np.ndarray:
    var = np.full(offs.shape[0], np.inf)
    for i in range(offs.shape[0]):
        ok = np.isfinite(offs[i, :, 0])
        if ok.sum() >= max(2, min_fraction * offs.shape[1]):
            o = offs[i, ok]
            var[i] = float(((o - o.mean(0)) ** 2).sum(1).mean())
    return var


def locate_votes(model: GraspModel, backbone: Backbone, tracer: Tracer) -> dict[str, list[Vote]]:
    """Traces the model's kept features on a perceived frame: per end effector, the
    features that fired, with their positions and grasp-point votes (camera frame). Runs
    with one torch thread, like ``FeatureLearner.learn`` (see there)."""
    with parallel.one_torch_thread():
        return _locate_votes(model, backbone, tracer)


def _locate_votes(model: GraspModel, backbone: Backbone, tracer: Tracer) -> dict[str, list[Vote]]:
    check_backbone(model, backbone)
    R_CT = table_rotation(tracer.p)
    tracer.prefetch(
        [tracer.feature_end(tuple(f)) for em in model.effectors.values() for f in em.features]
    )
    votes = {}
    for e, em in model.effectors.items():
        found = []
        for f, offs in zip(em.features, em.offsets_T):
            loc = tracer.locate_end(tracer.feature_end(tuple(f)))
            if loc.p_C is None or loc.response <= 0:
                continue
            ok = np.isfinite(offs[:, 0])
            found.append(
                Vote(tuple(f), loc.response, loc.p_C, loc.p_C + (R_CT @ offs[ok].T).T, loc.uv)
            )
        votes[e] = found
    return votes


def grasp_points(model: GraspModel, votes: dict[str, list[Vote]]) -> dict[str, np.ndarray]:
    """Response-weighted mean of the votes per end effector (conv5-max: the single
    strongest feature). Raises ``LearningError`` when too few features fired."""
    points = {}
    for e, em in model.effectors.items():
        found = votes.get(e, [])
        needed = max(1, min(model.config.min_votes, len(em.features)))
        if model.method == "conv5-max" and found:
            found = [max(found, key=lambda v: v.response)]
        elif len(found) < needed:
            raise NoGraspError(
                f"too few features fired for the {e.replace('_', ' ')}: {len(found)} of "
                f"{len(em.features)} (need {model.config.min_votes}); the object may not "
                f"be a {model.object_type}, or it is hidden"
            )
        w = np.concatenate([np.full(len(v.votes_C), v.response) for v in found])
        allv = np.concatenate([v.votes_C for v in found])
        points[e] = (allv * w[:, None]).sum(0) / w.sum()
    return points


def check_backbone(model: GraspModel, backbone: Backbone) -> None:
    if backbone.name != model.backbone or tuple(backbone.roles) != tuple(model.roles):
        raise LearningError(
            f"the model was trained with backbone {model.backbone} {model.roles}, not "
            f"{backbone.name} {tuple(backbone.roles)}"
        )


def conv5_score(model: GraspModel, backbone: Backbone, perception: Perception) -> float:
    """How strongly the model's conv-5 filters respond on a perceived object: the mean over
    ``model.conv5`` of each filter's max in-mask response divided by its mean on the
    demonstrations (``conv5_reference``; the raw response for older models). About 1 on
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
                frame, backbone, model.perception, model.config.locate_at, segmentation
            )
        elif tracer is None:
            tracer = Tracer(backbone, perception, locate_at=model.config.locate_at)
        votes = locate_votes(model, backbone, tracer)
    points = grasp_points(model, votes)
    seg = tracer.p.segmentation
    f = tracer.p.frame
    pts = object_points(f.depth, f.K, seg.raw_mask)
    view = (f.depth, f.K, seg.raw_mask)
    reason = sanity_check(points, seg.plane_C, pts, sanity, view)
    if reason is not None:
        raise NoGraspError(f"no grasp: {reason}")
    if model.method == "conv5-max":
        votes = {e: [max(v, key=lambda x: x.response)] for e, v in votes.items() if v}
    return GraspPrediction(points, votes, tracer.p)
