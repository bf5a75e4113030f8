"""Learning hierarchical CNN features from demonstrations (paper Section IV).

Consistent conv-5 filters (top N5 by summed log responses over the demonstrations), their
conv-4 children by the gradient of the single max conv-5 unit (top N4 by summed log
gradients), conv-3 children the same way (top N3): a tree of feature tuples (f5, f4, f3).
Each feature is located in 3D in every demonstration; its offsets to the demonstrated end
effectors are grasp offsets (``features.model``). Per end effector the N lowest-variance
features sharing one conv-5 parent are kept.

Zeros and logs: many in-mask units are exactly zero, so filters are ranked by
``log(a + eps)`` over the in-mask units (``FeatureConfig.eps``) rather than by a product,
and gradients, which can be negative, by ``log(max(g, 0) / max(G) + eps)`` per
back-propagation (normalised by the largest gradient of that pass).

Which features are candidates, and which are kept, is a *learning strategy*
(``LearningStrategy``), looked up by name in ``STRATEGIES``. The paper's five (Table II)
are built in: ``hier-feat`` (the tree above), ``baseline`` (the same tree's lowest filters
alone, located by their own max unit, no parent constraint), ``indv-filter`` (consistent
individual filters per layer), ``conv5-filter`` (individual conv-5 filters only) and
``conv5-max`` (the top conv-5 filters; the one with the largest response decides). Add
your own with ``register_strategy``; ``FeatureLearner.learn(records, method=...)`` then
learns with it, and ``features.prediction`` predicts with the model it makes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from drake_hiergrasp.errors import LearningError
from drake_hiergrasp.features import parallel
from drake_hiergrasp.features.anchoring import AnchorConfig, learn_anchors, perceived_extent
from drake_hiergrasp.features.model import (
    EFFECTORS,
    VOTING,
    EffectorModel,
    FeatureConfig,
    GraspModel,
    hand_posture,
    table_rotation,
)
from drake_hiergrasp.features.tracing import Tracer
from drake_hiergrasp.perception.backbones import Backbone
from drake_hiergrasp.perception.masked_cnn import Perception, PerceptionConfig, perceive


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


# -- strategies ---------------------------------------------------------------------------
@dataclass
class Candidates:
    """What a strategy proposes before the features are located in the demonstrations."""

    conv5: list[int]
    """The model's conv-5 filters (``GraspModel.conv5``)."""
    tree: dict[str, list[int]]
    """The feature tree (``GraspModel.tree``); empty for strategies without one."""
    features: dict[str, list[tuple[int, ...]]]
    """Candidate feature keys per end effector (``EffectorModel.features``)."""


class CandidateOffsets(NamedTuple):
    """The candidates of one end effector, located in every demonstration."""

    features: list[tuple[int, ...]]
    offsets_T: np.ndarray
    """(F, R, 3) grasp offsets in each demonstration's table frame (NaN: not located)."""
    variance: np.ndarray
    """(F,) mean squared deviation of the offsets (m^2); inf where located too rarely."""


class LearningStrategy:
    """How a model's features are chosen: ``candidates`` proposes features from the
    demonstrations' forward passes, ``select`` keeps some of them once their grasp offsets
    are known. ``voting`` says how the kept features vote at test time (``VOTING``).

    Subclass it, give it a ``name`` and ``register_strategy`` an instance; the default
    ``select`` keeps the ``kept(config)`` lowest-variance candidates per end effector."""

    name: str = ""
    voting: str = "mean"

    def candidates(self, learner: FeatureLearner, tracers: list[Tracer]) -> Candidates:
        raise NotImplementedError

    def kept(self, config: FeatureConfig) -> int:
        """How many features are kept per end effector."""
        return config.n

    def select(
        self, learner: FeatureLearner, located: dict[str, CandidateOffsets], candidates: Candidates
    ) -> dict[str, EffectorModel]:
        return lowest_variance(located, self.kept(learner.config))


def lowest_variance(located: dict[str, CandidateOffsets], n: int) -> dict[str, EffectorModel]:
    """Per end effector, the ``n`` located candidates with the lowest offset variance."""
    out = {}
    for e, (feats, offs, var) in located.items():
        order = [i for i in np.argsort(var) if np.isfinite(var[i])][:n]
        out[e] = EffectorModel([feats[i] for i in order], offs[order], var[order])
    return out


def one_parent(
    located: dict[str, CandidateOffsets], conv5: Sequence[int], n: int
) -> dict[str, EffectorModel]:
    """The paper's selection: one conv-5 parent for all end effectors, the one whose ``n``
    best features per end effector have the lowest mean variance; then, per end effector,
    that parent's ``n`` lowest-variance features."""
    best, best_cost = None, np.inf
    for f5 in conv5:
        cost = 0.0
        for _e, (feats, _offs, var) in located.items():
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
    for e, (feats, offs, var) in located.items():
        idx = [i for i, f in enumerate(feats) if f[0] == best and np.isfinite(var[i])]
        idx = sorted(idx, key=lambda i: var[i])[:n]
        out[e] = EffectorModel([feats[i] for i in idx], offs[idx], var[idx])
    return out


def feature_tree(
    learner: FeatureLearner, tracers: list[Tracer], conv5: Sequence[int]
) -> dict[str, list[int]]:
    """The tree below ``conv5``: 'f5' → its conv-4 children, 'f5/f4' → their conv-3
    children (``FeatureLearner.children4`` / ``children3``)."""
    tree: dict[str, list[int]] = {}
    for f5 in conv5:
        tree[str(f5)] = learner.children4(tracers, f5)
        for f4 in tree[str(f5)]:
            tree[f"{f5}/{f4}"] = learner.children3(tracers, f5, f4)
    return tree


def _per_effector(conv4_feats: list, conv3_feats: list) -> dict[str, list[tuple[int, ...]]]:
    """The hand frame takes conv-4 level candidates, the tips conv-3 level ones."""
    return {"hand_frame": conv4_feats, "thumb_tip": conv3_feats, "index_tip": conv3_feats}


class HierFeat(LearningStrategy):
    """Hierarchical features (f5, f4) for the hand frame and (f5, f4, f3) for the tips,
    all kept features under one conv-5 parent (paper Section IV)."""

    name = "hier-feat"

    def candidates(self, learner: FeatureLearner, tracers: list[Tracer]) -> Candidates:
        conv5 = learner.consistent_conv5(tracers, learner.config.n5)
        tree = feature_tree(learner, tracers, conv5)
        conv4 = [(f5, f4) for f5 in conv5 for f4 in tree[str(f5)]]
        conv3 = [(f5, f4, f3) for f5 in conv5 for f4 in tree[str(f5)] for f3 in tree[f"{f5}/{f4}"]]
        return Candidates(conv5, tree, _per_effector(conv4, conv3))

    def select(
        self, learner: FeatureLearner, located: dict[str, CandidateOffsets], candidates: Candidates
    ) -> dict[str, EffectorModel]:
        return one_parent(located, candidates.conv5, self.kept(learner.config))


class Baseline(LearningStrategy):
    """The hier-feat tree's conv-4 and conv-3 filters, each on its own: located by its own
    max unit, with no parent constraint (paper Table II, "baseline")."""

    name = "baseline"

    def candidates(self, learner: FeatureLearner, tracers: list[Tracer]) -> Candidates:
        conv5 = learner.consistent_conv5(tracers, learner.config.n5)
        tree = feature_tree(learner, tracers, conv5)
        conv4 = sorted({(-4, f4) for f5 in conv5 for f4 in tree[str(f5)]})
        conv3 = sorted(
            {(-3, f3) for f5 in conv5 for f4 in tree[str(f5)] for f3 in tree[f"{f5}/{f4}"]}
        )
        return Candidates(conv5, tree, _per_effector(conv4, conv3))


class IndvFilter(LearningStrategy):
    """Consistent individual conv-4 and conv-3 filters, as many as the tree has features
    per layer (paper Table II, "indv-filter")."""

    name = "indv-filter"

    def candidates(self, learner: FeatureLearner, tracers: list[Tracer]) -> Candidates:
        cfg = learner.config
        i3, i4, _ = learner.net.role_indices
        conv5 = learner.consistent_conv5(tracers, cfg.n5)
        n4 = cfg.n5 * cfg.n4
        conv4 = [(-4, f) for f in learner.consistent_layer_filters(tracers, i4, n4)]
        conv3 = [(-3, f) for f in learner.consistent_layer_filters(tracers, i3, n4 * cfg.n3)]
        return Candidates(conv5, {}, _per_effector(conv4, conv3))


class Conv5Filter(LearningStrategy):
    """Consistent individual conv-5 filters for every end effector (paper Table II,
    "conv5-filter")."""

    name = "conv5-filter"

    def count(self, config: FeatureConfig) -> int:
        """How many conv-5 filters are candidates."""
        return config.n5 * config.n4

    def candidates(self, learner: FeatureLearner, tracers: list[Tracer]) -> Candidates:
        conv5 = learner.consistent_conv5(tracers, self.count(learner.config))
        feats = [(-5, f) for f in conv5]
        return Candidates(conv5, {}, _per_effector(feats, feats))


class Conv5Max(Conv5Filter):
    """The top N5 conv-5 filters; at test time the one with the largest response decides
    (paper Table II, "conv5-max")."""

    name = "conv5-max"
    voting = "strongest"

    def count(self, config: FeatureConfig) -> int:
        return config.n5

    def kept(self, config: FeatureConfig) -> int:
        return config.n5


STRATEGIES: dict[str, LearningStrategy] = {}
"""The learning strategies by name (``register_strategy`` adds one)."""


def register_strategy(strategy: LearningStrategy, replace: bool = False) -> LearningStrategy:
    """Makes ``strategy`` available as ``FeatureLearner.learn(..., method=strategy.name)``
    (and to ``model_io.load_model``). A name already taken is refused unless ``replace``."""
    if not strategy.name:
        raise LearningError(f"strategy {type(strategy).__name__} has no name")
    if strategy.voting not in VOTING:
        raise LearningError(
            f"strategy '{strategy.name}': voting '{strategy.voting}' is unknown; use one of "
            f"{VOTING}"
        )
    if strategy.name in STRATEGIES and not replace:
        raise LearningError(
            f"a strategy named '{strategy.name}' is registered already; pass replace=True "
            "to replace it"
        )
    STRATEGIES[strategy.name] = strategy
    return strategy


def strategy_named(method: str) -> LearningStrategy:
    """The registered strategy called ``method``, or a ``LearningError`` naming them all."""
    if method not in STRATEGIES:
        raise LearningError(f"unknown method '{method}'; choose from {tuple(STRATEGIES)}")
    return STRATEGIES[method]


for _s in (HierFeat(), Baseline(), IndvFilter(), Conv5Filter(), Conv5Max()):
    register_strategy(_s)
METHODS = tuple(STRATEGIES)
"""The paper's five methods (Table II), built in."""


# -- the learner --------------------------------------------------------------------------
class FeatureLearner:
    """Learns a ``GraspModel`` from demonstrations (records of one grasp type).

    ``tracers`` memoises each record's forward pass and traced paths by record id; pass
    the same dict to share them between cross-validation folds. ``workers``: processes for
    the per-record work (perceiving, locating features; ``parallel.default_workers()``
    when None, 1 for none); results are the same either way. ``also_rules``: more
    ``LocateRule``s the new tracers memoise locations by (``Tracer``'s ``also``).
    """

    def __init__(
        self,
        backbone: Backbone,
        config: FeatureConfig | None = None,
        perception_config: PerceptionConfig | None = None,
        tracers: dict | None = None,
        workers: int | None = None,
        also_rules: tuple = (),
    ):
        self.net = backbone
        self.config = config or FeatureConfig()
        self.perception_config = perception_config or PerceptionConfig()
        self.tracers = tracers if tracers is not None else {}
        self.workers = parallel.default_workers() if workers is None else workers
        self.also_rules = tuple(also_rules)

    def tracer(self, record) -> Tracer:
        key = record.record_id
        if key not in self.tracers:
            p = perceive(record.frame, self.net, self.perception_config)
            self.tracers[key] = self._new_tracer(p)
        return self.tracers[key]

    def _new_tracer(self, p) -> Tracer:
        rule = self.config.locate_rule()
        return Tracer(self.net, p, locate_at=self.config.locate_at, rule=rule, also=self.also_rules)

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
            self.tracers[todo[i].record_id] = self._new_tracer(p)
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
            jobs[i][0].remember(new)

    # -- the tree -----------------------------------------------------------------------
    def consistent_conv5(self, tracers: list[Tracer], k: int) -> list[int]:
        """The ``k`` conv-5 filters with the highest summed log in-mask responses."""
        i5, cfg = self.net.role_indices[2], self.config
        total = None
        for t in tracers:
            s = t.memo(
                ("log", i5, cfg.eps), _log_score, t.a[i5][0], _mask_at(self.net, t.p, i5), cfg.eps
            )
            total = s if total is None else total + s
        return _top(total, k)

    def children4(self, tracers: list[Tracer], f5: int) -> list[int]:
        """The N4 conv-4 filters with the highest summed log gradients of f5's max unit."""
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
        """The N3 conv-3 filters with the highest summed log gradients of (f5, f4)'s unit."""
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
        """The ``k`` filters of ``stage`` with the highest summed log in-mask responses."""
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
        """Learns from ``records`` (all of one grasp type) with the strategy ``method``
        (``STRATEGIES``).

        Runs with one torch thread per process (the caller's setting is restored after):
        the work is many small tensor operations, which two threads do no faster, and
        much slower when the cores are shared with other jobs; records are spread over
        ``workers`` processes instead (``parallel``)."""
        with parallel.one_torch_thread():
            return self._learn(records, method, progress)

    def _learn(self, records: list, method: str, progress: Callable | None) -> GraspModel:
        strategy = strategy_named(method)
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
        candidates = strategy.candidates(self, tracers)
        located = self.locate(tracers, records, R_CT, candidates.features)
        conv5 = candidates.conv5
        return GraspModel(
            method=method,
            object_type=records[0].object_type,
            backbone=self.net.name,
            roles=tuple(self.net.roles),
            config=cfg,
            conv5=conv5,
            tree=candidates.tree,
            effectors=strategy.select(self, located, candidates),
            training_records=[r.record_id for r in records],
            perception=self.perception_config,
            posture=hand_posture(records, R_CT),
            conv5_reference=[float(np.mean([t.conv5_max(f)[1] for t in tracers])) for f in conv5],
            voting=strategy.voting,
            anchors=self._anchors(records, tracers, cfg.hand_anchor) if cfg.anchor else None,
        )

    @staticmethod
    def _anchors(records: list, tracers: list[Tracer], hand_anchor: str):
        """Where the demonstrated points lie on each demonstration's observed object."""
        config = AnchorConfig()
        demos = []
        for r, t in zip(records, tracers):
            points = {"hand_frame": r.p_CH, "thumb_tip": r.p_CT, "index_tip": r.p_CI}
            demos.append((points, perceived_extent(t.p, (r.p_CT + r.p_CI) / 2, config)))
        return learn_anchors(demos, config, hand_anchor)

    def locate(
        self,
        tracers: list[Tracer],
        records: list,
        R_CT: list[np.ndarray],
        features: dict[str, list[tuple[int, ...]]],
    ) -> dict[str, CandidateOffsets]:
        """Locates every candidate feature in every demonstration: per end effector, the
        grasp offsets in each demonstration's table frame and their variance."""
        all_feats = sorted({f for feats in features.values() for f in feats})
        self._prefetch_all(tracers, all_feats)
        positions = {f: [t.locate_end(t.feature_end(f)) for t in tracers] for f in all_feats}
        targets = {
            "hand_frame": [r.p_CH for r in records],
            "thumb_tip": [r.p_CT for r in records],
            "index_tip": [r.p_CI for r in records],
        }
        located = {}
        for e in EFFECTORS:
            feats = features[e]
            offs = np.full((len(feats), len(records), 3), np.nan)
            for i, f in enumerate(feats):
                for r, loc in enumerate(positions[f]):
                    if loc.p_C is not None:
                        offs[i, r] = R_CT[r].T @ (targets[e][r] - loc.p_C)
            located[e] = CandidateOffsets(
                feats, offs, _variances(offs, self.config.min_located_fraction)
            )
        return located


def _variances(offs: np.ndarray, min_fraction: float) -> np.ndarray:
    var = np.full(offs.shape[0], np.inf)
    for i in range(offs.shape[0]):
        ok = np.isfinite(offs[i, :, 0])
        if ok.sum() >= max(2, min_fraction * offs.shape[1]):
            o = offs[i, ok]
            var[i] = float(((o - o.mean(0)) ** 2).sum(1).mean())
    return var
