"""Table I with its configuration chosen inside each fold: nested leave-one-object-out.

Reproduce:  .venv/bin/python experiments/nested_cv.py --dataset data/r2_grasps_paper.h5
(needs the dataset: '.venv/bin/hiergrasp dataset build --paper')

For each outer fold (one held-out object of a grasp type) every candidate configuration
(``CANDIDATES``) is scored by an inner leave-one-object-out on that fold's training objects
alone; the candidate with the lowest inner error is learned from all the fold's training
objects and tested on the held-out object. The held-out object never takes part in the
choice made for it, so the outer errors are not selected on their own folds.

The inner models are shared: the model learned without objects {a, b} is the inner fold of
outer fold a that holds out b, and that of outer fold b that holds out a. A type with k
objects needs k(k-1)/2 inner models and k outer ones per candidate. The candidates differ
only in learning and in where features are located or how their votes are used, so they
share one run's forward passes and traced paths (``Evaluator``'s memoised ``Tracer``s).
Candidates that change perception (the crop, the backbone, the layer roles) would each need
their own; they are measured as ablations on the development renders
(``cuboid_ablation.py``) and left out here for time (``--candidates`` takes any of
``CANDIDATES``).

Writes experiments/results/nested_cv.{json,md}.
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np
from tqdm import tqdm

from drake_hiergrasp.experiments.common import argv_or_sys, command, evaluator, parser, write
from drake_hiergrasp.features.evaluation import cv_summary, summarise_errors
from drake_hiergrasp.features.model import EFFECTORS

CANDIDATES: dict[str, dict] = {
    "default": {},
    "no-anchor": {"anchor": False},
    "n25": {"n": 25},
    "top20": {"locate_by": "top", "locate_top_fraction": 0.2},
}
"""Each candidate as its change to ``FeatureConfig()`` (the default: anchoring on, 15
features per end effector, the gradient-weighted mean): the paper's vote without the
anchoring, more features kept, and features located at the mean of their strongest 20 %
of gradient pixels."""


def fold_score(summary: dict) -> float:
    """An inner fold's error: the mean of its thumb, index and hand-frame errors (m); inf
    when it found no grasp."""
    v = [summary[e] for e in EFFECTORS]
    return float(np.mean(v)) if np.all(np.isfinite(v)) else float("inf")


def choose(pair_scores: dict[str, dict], held_out: str, objects: list[str]) -> tuple[str, dict]:
    """The candidate chosen for outer fold ``held_out``: the lowest mean over the other
    ``objects`` b of the score on b of the model learned without {held_out, b}
    (``pair_scores[candidate][frozenset({held_out, b})][b]``), ties to the earlier
    candidate; with every candidate's inner score."""
    inner = {
        c: float(np.mean([s[frozenset((held_out, b))][b] for b in objects if b != held_out]))
        for c, s in pair_scores.items()
    }
    return min(inner, key=lambda c: (inner[c], list(inner).index(c))), inner


def nested_cross_validation(ev, candidates: list[str], progress: bool = True) -> dict:
    """The nested leave-one-object-out of ``ev`` (an ``Evaluator``) over ``candidates``."""
    t0 = time.perf_counter()
    base = ev.config
    configs = {c: dataclasses.replace(base, **CANDIDATES[c]) for c in candidates}
    # Every candidate's location rule is memoised by the same tracers (made on first use).
    ev.also_rules = tuple(dict.fromkeys(cfg.locate_rule() for cfg in configs.values()))
    folds = ev.cv_folds()
    by_type: dict[str, list[str]] = {}
    for t, name in folds:
        by_type.setdefault(t, []).append(name)
    runs = [
        (t, c, frozenset(pair))
        for t, objs in by_type.items()
        for c in candidates
        for pair in itertools.combinations(objs, 2)
    ] + [(t, c, frozenset((name,))) for t, name in folds for c in candidates]
    pair_scores: dict = {t: {c: {} for c in candidates} for t in by_type}
    outer: dict = {c: {} for c in candidates}
    for t, c, left_out in tqdm(runs, desc="nested CV models", disable=not progress):
        ev.config = configs[c]
        for tracer in ev.tracers.values():
            tracer.use_rule(ev.config.locate_rule())
        if len(left_out) == 1:
            (name,) = left_out
            outer[c][name] = ev.cv_fold("hier-feat", t, name)
        else:
            pair_scores[t][c][left_out] = _pair_scores(ev, t, left_out)
    chosen, inner_scores, per_object = {}, {}, {}
    for t, name in folds:
        c, inner = choose(pair_scores[t], name, by_type[t])
        chosen[name], inner_scores[name] = c, inner
        per_object[name] = outer[c][name] | {"candidate": c}
    nested = cv_summary("hier-feat", per_object, folds)
    plain = {c: cv_summary("hier-feat", outer[c], folds)["average"] for c in candidates}
    return {
        "candidates": {c: CANDIDATES[c] for c in candidates},
        "chosen": chosen,
        "inner_scores": inner_scores,
        "per_object": nested["per_object"],
        "average": nested["average"],
        "plain_average": plain,
        "models": len(runs),
        "seconds": time.perf_counter() - t0,
    }


def _pair_scores(ev, grasp_type: str, pair: frozenset) -> dict[str, float]:
    """Learns without both objects of ``pair``; the score (``fold_score``) on each."""
    train = [
        ev.record(i)
        for i in ev.ds.select(grasp_type=grasp_type, split="single")
        if ev.record(i).object_name not in pair
    ]
    model = ev.learner().learn(train, "hier-feat")
    return {
        b: fold_score(
            summarise_errors(ev.errors(model, ev.ds.select(object_name=b, split="single")))
        )
        for b in pair
    }


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Runs the nested cross-validation with command-line arguments ``argv``."""
    argv = argv_or_sys(argv)
    p = parser(__doc__, prog)
    p.add_argument(
        "--candidates",
        nargs="+",
        default=list(CANDIDATES),
        choices=list(CANDIDATES),
        help="the configurations the inner folds choose among",
    )
    args = p.parse_args(argv)
    ev = evaluator(args)
    res = nested_cross_validation(ev, args.candidates)
    lines = [
        "| object | type | chosen | thumb tip (cm) | index tip (cm) | hand frame (cm) | no grasp |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in res["per_object"].items():
        lines.append(
            f"| {name} | {r['type']} | {r['candidate']} | {100 * r['thumb_tip']:.2f} | "
            f"{100 * r['index_tip']:.2f} | {100 * r['hand_frame']:.2f} | "
            f"{r['no_grasp']} of {r['records']} |"
        )
    for t, a in res["average"].items():
        lines.append(
            f"| **average {t}s** | | | **{100 * a['thumb_tip']:.2f}** | "
            f"**{100 * a['index_tip']:.2f}** | **{100 * a['hand_frame']:.2f}** | "
            f"{a['no_grasp']} |"
        )
    plain = [
        "",
        "Each candidate fixed for every fold (plain leave-one-object-out; for comparison "
        "only, not a choice):",
        "",
        "| candidate | change | cyl thumb | cyl index | cyl hand | cub thumb | cub index | "
        "cub hand |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c, avg in res["plain_average"].items():
        cells = " | ".join(
            f"{100 * avg[t][e]:.2f}"
            for t in ("cylinder", "cuboid")
            for e in ("thumb_tip", "index_tip", "hand_frame")
        )
        plain.append(f"| {c} | {res['candidates'][c] or 'FeatureConfig()'} | {cells} |")
    md = (
        "Nested leave-one-object-out cross-validation: per outer fold, the configuration "
        "with the lowest inner leave-one-object-out error on the fold's training objects "
        f"(candidates {', '.join(res['candidates'])}), then tested on the held-out object. "
        f"{res['models']} models, {res['seconds']:.0f} s on this machine.\n\n"
        + "\n".join(lines + plain)
    )
    write(args, "nested_cv", res, md, command("nested_cv", argv, prog))
    return 0


if __name__ == "__main__":
    main()
