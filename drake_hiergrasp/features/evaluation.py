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
from drake_hiergrasp.errors import LearningError
from drake_hiergrasp.features.learning import FeatureLearner
from drake_hiergrasp.features.model import EFFECTORS, FeatureConfig, grasp_frame
from drake_hiergrasp.features.prediction import predict
from drake_hiergrasp.perception.backbones import Backbone
from drake_hiergrasp.perception.masked_cnn import PerceptionConfig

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
    also_rules: tuple = ()
    """More ``LocateRule``s the tracers memoise locations by (``FeatureLearner``)."""
    tracers: dict = field(default_factory=dict)
    _records: dict = field(default_factory=dict)

    def record(self, i: int):
        if i not in self._records:
            self._records[i] = self.ds[i]
        return self._records[i]

    def learner(self) -> FeatureLearner:
        return FeatureLearner(
            self.backbone, self.config, self.perception, self.tracers, also_rules=self.also_rules
        )

    def errors(self, model, indices: list[int]) -> list[dict]:
        """Per record: error (m) of each end effector, or None when no grasp was found."""
        learner = self.learner()
        out = []
        for i in indices:
            r = self.record(i)
            try:
                pred = predict(model, self.backbone, tracer=learner.tracer(r))
            except LearningError as e:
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
                R_CG = grasp_frame(p_T, p_I, learner.tracer(r).p.segmentation.up_C)
                p_H = (p_T + p_I) / 2 + R_CG @ model.posture.p_GH
                err[HAND_FROM_TIPS] = float(np.linalg.norm(p_H - r.p_CH))
            out.append(err)
        return out

    def cross_validation(self, method: str = "hier-feat") -> dict:
        """Leave one object out: train on the other objects of its type, test on its
        single-object records."""
        t0 = time.perf_counter()
        per_object, average = {}, {}
        for grasp_type in ("cylinder", "cuboid"):
            objects = self.ds.objects(split="single", grasp_type=grasp_type)
            for name in tqdm(objects, desc=f"{method} CV {grasp_type}", disable=not self.progress):
                train = [
                    self.record(i)
                    for i in self.ds.select(
                        grasp_type=grasp_type, split="single", exclude_object=name
                    )
                ]
                model = self.learner().learn(train, method)
                errs = self.errors(model, self.ds.select(object_name=name, split="single"))
                per_object[name] = _summarise(errs) | {"type": grasp_type}
            rows = [per_object[n] for n in objects]
            keys = EFFECTORS + ((HAND_FROM_TIPS,) if all(HAND_FROM_TIPS in r for r in rows) else ())
            average[grasp_type] = {e: float(np.nanmean([r[e] for r in rows])) for e in keys}
            average[grasp_type]["no_grasp"] = int(sum(r["no_grasp"] for r in rows))
        return {
            "method": method,
            "per_object": per_object,
            "average": average,
            "seconds": time.perf_counter() - t0,
        }

    def clutter(self, method: str = "hier-feat", criteria: ClutterCriteria | None = None) -> dict:
        """Train on all single-object records of a type, test on its clutter scenes."""
        criteria = criteria or ClutterCriteria()
        failures, cases = 0, []
        for grasp_type in ("cylinder", "cuboid"):
            train = [self.record(i) for i in self.ds.select(grasp_type=grasp_type, split="single")]
            model = self.learner().learn(train, method)
            for err in self.errors(model, self.ds.select(grasp_type=grasp_type, split="clutter")):
                ok = (
                    "failed" not in err
                    and err["thumb_tip"] < criteria.finger
                    and err["index_tip"] < criteria.finger
                    and err["hand_frame"] < criteria.hand
                )
                failures += not ok
                cases.append(err | {"success": bool(ok)})
        return {"method": method, "failures": failures, "total": len(cases), "cases": cases}


def _summarise(errs: list[dict]) -> dict:
    ok = [e for e in errs if "failed" not in e]
    out = {"records": len(errs), "no_grasp": len(errs) - len(ok)}
    for e in EFFECTORS + ((HAND_FROM_TIPS,) if ok and HAND_FROM_TIPS in ok[0] else ()):
        # Mean over the records that got a grasp; those that did not are counted in
        # "no_grasp" (and reported next to the means).
        out[e] = float(np.mean([x[e] for x in ok])) if ok else float("nan")
    return out
