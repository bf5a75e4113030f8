"""The paper's experiments on the dataset: cross-validation (Table I) and the comparison of
methods on single objects and clutter (Table II).

Forward passes and traced paths are memoised per record (``TracerCache``), so the folds and
methods share them; the numbers are exactly those of independent runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.errors import FrameError, LearningError
from drake_hiergrasp.features.learning import FeatureLearner
from drake_hiergrasp.features.model import EFFECTORS, FeatureConfig, grasp_frame
from drake_hiergrasp.features.prediction import predict
from drake_hiergrasp.features.selection import choose_object
from drake_hiergrasp.perception.backbones import Backbone
from drake_hiergrasp.perception.masked_cnn import PerceptionConfig
from drake_hiergrasp.perception.segmentation import segment_object

HAND_FROM_TIPS = "hand_from_tips"
"""Error key of the hand position implied by the predicted tips (not one of the paper's)."""
TARGET_FIELD = {"hand_frame": "p_CH", "thumb_tip": "p_CT", "index_tip": "p_CI"}


@dataclass
class ClutterCriteria:
    """A clutter case succeeds when both finger errors and the hand error are below these
    (paper Section V: 5 cm and 10 cm)."""

    finger: float = 0.05
    hand: float = 0.10


@dataclass
class Evaluator:
    """Runs learning and prediction over a dataset with shared, memoised perception."""

    ds: GraspDataset
    backbone: Backbone
    config: FeatureConfig = field(default_factory=FeatureConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    progress: bool = True
    workers: int | None = None
    """Processes for learning's per-record work (None: ``parallel.default_workers()``; 1
    where the folds themselves run in parallel, ``drake_hiergrasp.jobs``)."""
    also_rules: tuple = ()
    """More ``LocateRule``s the tracers memoise locations by (``FeatureLearner``)."""
    tracers: dict = field(default_factory=dict)
    _records: dict = field(default_factory=dict)
    _clutter_models: dict = field(default_factory=dict)

    def record(self, i: int):
        if i not in self._records:
            self._records[i] = self.ds[i]
        return self._records[i]

    def learner(self) -> FeatureLearner:
        return FeatureLearner(
            self.backbone,
            self.config,
            self.perception,
            self.tracers,
            workers=self.workers,
            also_rules=self.also_rules,
        )

    def errors(self, model, indices: list[int], choose: bool = False) -> list[dict]:
        """Per record: error (m) of each end effector, or None when no grasp was found.

        ``choose``: the record's scene is split into its object regions and the model grasps
        the one its conv-5 features respond to most (``selection.choose_object``, as
        ``grasp_in_scene`` does for a scene without a target); otherwise the whole table top
        is perceived in one mask and the features find the object (the paper's protocol)."""
        learner = self.learner()
        out = []
        for i in indices:
            r = self.record(i)
            # A scene split into objects may leave none to choose (a failed case); a whole
            # frame that cannot be segmented is a broken dataset, and ends the run.
            caught = (LearningError, FrameError) if choose else LearningError
            try:
                tracer = self._chosen_tracer(model, r) if choose else learner.tracer(r)
                pred = predict(model, self.backbone, tracer=tracer)
            except caught as e:
                out.append({"record": r.record_id, "failed": str(e)})
                continue
            err = {"record": r.record_id} | {
                e: float(np.linalg.norm(pred.points_C[e] - getattr(r, TARGET_FIELD[e])))
                for e in EFFECTORS
            }
            if model.posture is not None and model.posture.p_GH is not None:
                # The hand placed by the predicted tips and the demonstrations' mean hand
                # placement (what the trials' ``hand_from_tips`` uses).
                p_T, p_I = pred.points_C["thumb_tip"], pred.points_C["index_tip"]
                R_CG = grasp_frame(p_T, p_I, tracer.p.segmentation.up_C)
                p_H = (p_T + p_I) / 2 + R_CG @ model.posture.p_GH
                err[HAND_FROM_TIPS] = float(np.linalg.norm(p_H - r.p_CH))
            out.append(err)
        return out

    def _chosen_tracer(self, model, record):
        """The tracer of the object region of ``record``'s scene that ``model``'s conv-5
        features choose (``errors(choose=True)``)."""
        seg = segment_object(record.frame, model.perception.segmentation)
        return choose_object([model], self.backbone, record.frame, seg).tracer

    def cv_folds(self) -> list[tuple[str, str]]:
        """The cross-validation's folds: (grasp type, held-out object), in order."""
        return [
            (t, name)
            for t in ("cylinder", "cuboid")
            for name in self.ds.objects(split="single", grasp_type=t)
        ]

    def cv_fold(self, method: str, grasp_type: str, name: str) -> dict:
        """One fold: learn from the other objects of ``grasp_type``, test on ``name``'s
        single-object records; its error summary."""
        train = [
            self.record(i)
            for i in self.ds.select(grasp_type=grasp_type, split="single", exclude_object=name)
        ]
        model = self.learner().learn(train, method)
        errs = self.errors(model, self.ds.select(object_name=name, split="single"))
        return summarise_errors(errs) | {"type": grasp_type}

    def cross_validation(self, method: str = "hier-feat") -> dict:
        """Leave one object out: train on the other objects of its type, test on its
        single-object records."""
        t0 = time.perf_counter()
        folds = self.cv_folds()
        per_object = {
            name: self.cv_fold(method, t, name)
            for t, name in tqdm(folds, desc=f"{method} CV", disable=not self.progress)
        }
        return cv_summary(method, per_object, folds) | {"seconds": time.perf_counter() - t0}

    def clutter_model(self, method: str, grasp_type: str):
        """``method``'s model from all single-object records of ``grasp_type`` (memoised,
        by the learning settings too: an ablation may change ``config`` between runs)."""
        key = (method, grasp_type, repr(self.config), repr(self.perception))
        if key not in self._clutter_models:
            train = [self.record(i) for i in self.ds.select(grasp_type=grasp_type, split="single")]
            self._clutter_models[key] = self.learner().learn(train, method)
        return self._clutter_models[key]

    def clutter_cases(
        self, method: str, grasp_type: str, criteria: ClutterCriteria, choose: bool = False
    ) -> list:
        """Train on all single-object records of ``grasp_type``, test on its clutter
        scenes: one case per scene (its errors and ``success``); ``choose``: the object
        chosen by the model's conv-5 features first (``errors``)."""
        model = self.clutter_model(method, grasp_type)
        cases = []
        scenes = self.ds.select(grasp_type=grasp_type, split="clutter")
        for err in self.errors(model, scenes, choose):
            ok = (
                "failed" not in err
                and err["thumb_tip"] < criteria.finger
                and err["index_tip"] < criteria.finger
                and err["hand_frame"] < criteria.hand
            )
            cases.append(err | {"success": bool(ok)})
        return cases

    def clutter(
        self,
        method: str = "hier-feat",
        criteria: ClutterCriteria | None = None,
        choose: bool = False,
    ) -> dict:
        """Train on all single-object records of a type, test on its clutter scenes
        (``choose``: see ``errors``)."""
        criteria = criteria or ClutterCriteria()
        cases = [
            c
            for t in ("cylinder", "cuboid")
            for c in self.clutter_cases(method, t, criteria, choose)
        ]
        return clutter_summary(method, cases)


def cv_summary(method: str, per_object: dict, folds: list[tuple[str, str]]) -> dict:
    """Table I's figures from the folds' summaries (``Evaluator.cv_fold``): per object, and
    averaged over the objects of each grasp type."""
    average = {}
    for grasp_type in ("cylinder", "cuboid"):
        rows = [per_object[n] for t, n in folds if t == grasp_type]
        if not rows:
            continue
        keys = EFFECTORS + ((HAND_FROM_TIPS,) if all(HAND_FROM_TIPS in r for r in rows) else ())
        average[grasp_type] = {e: float(np.nanmean([r[e] for r in rows])) for e in keys}
        average[grasp_type]["no_grasp"] = int(sum(r["no_grasp"] for r in rows))
    per_object = {n: per_object[n] for _, n in folds}
    return {"method": method, "per_object": per_object, "average": average}


def clutter_summary(method: str, cases: list[dict]) -> dict:
    """Table II's clutter figures from the cases (``Evaluator.clutter_cases``)."""
    failures = sum(not c["success"] for c in cases)
    return {"method": method, "failures": failures, "total": len(cases), "cases": cases}


def summarise_errors(errs: list[dict]) -> dict:
    ok = [e for e in errs if "failed" not in e]
    out = {"records": len(errs), "no_grasp": len(errs) - len(ok)}
    for e in EFFECTORS + ((HAND_FROM_TIPS,) if ok and HAND_FROM_TIPS in ok[0] else ()):
        # Mean over the records that got a grasp; those that did not are counted in
        # "no_grasp" (and reported next to the means).
        out[e] = float(np.mean([x[e] for x in ok])) if ok else float("nan")
    return out
