"""Paper Table II: hier-feat against baseline, indv-filter, conv5-filter and conv5-max.

Reproduce:  .venv/bin/python experiments/comparison.py
       (or .venv/bin/hiergrasp evaluate compare [options])
(needs data/r2_grasps.h5: '.venv/bin/hiergrasp dataset build')

Single object: the cross-validation average grasp position error (cm), averaged over the
three end effectors and both object types. Clutter: train on all 60 single-object records of
a type, test on its 12 cluttered scenes; a case fails unless thumb and index errors are both
below 5 cm and the hand-frame error below 10 cm. The clutter scenes are run twice: the
whole scene in one mask (the paper's protocol) and with the object region chosen first by
the model's conv-5 features (``selection.choose_object``, as ``grasp_in_scene`` does). Writes
experiments/results/comparison.{json,md}.
"""

from __future__ import annotations

import numpy as np

from drake_hiergrasp.experiments.common import argv_or_sys, command, parser, run_evaluation, write
from drake_hiergrasp.features.learning import METHODS
from drake_hiergrasp.features.model import EFFECTORS
from drake_hiergrasp.jobs import add_runner_options, runner_from_args

PAPER_CV_CM = {
    "hier-feat": 1.719,
    "baseline": 1.805,
    "indv-filter": 2.114,
    "conv5-filter": 1.755,
    "conv5-max": 2.138,
}
PAPER_CLUTTER = {
    "hier-feat": 2,
    "baseline": 20,
    "indv-filter": 13,
    "conv5-filter": 19,
    "conv5-max": 2,
}
BOOTSTRAP = 10_000
"""Resamples of the held-out objects for the interval of hier-feat's gap to each method."""
ROUNDING_CM = 1e-9
"""Per-object differences smaller than this (cm) are float rounding: two methods that place
the same points sum their errors in another order (1e-16-1e-15 cm)."""


def per_object_cm(cv: dict) -> dict[str, float]:
    """Each held-out object's single-object error (cm): the mean over the three end
    effectors of its fold (``Evaluator.cross_validation``'s ``per_object``)."""
    return {n: 100 * float(np.mean([r[e] for e in EFFECTORS])) for n, r in cv["per_object"].items()}


def paired_gap(ours: dict[str, float], theirs: dict[str, float], seed: int = 0) -> dict:
    """hier-feat's error minus another method's, object by object (the same folds): the
    mean over the objects (the gap between their Table II figures) and a 95 % bootstrap
    interval over the objects (``BOOTSTRAP`` resamples, ``seed``); differences under
    ``ROUNDING_CM`` count as none."""
    names = sorted(ours)
    d = np.array([ours[n] - theirs[n] for n in names])
    d[np.abs(d) < ROUNDING_CM] = 0.0
    boots = d[np.random.default_rng(seed).integers(0, len(d), (BOOTSTRAP, len(d)))].mean(1)
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return {"mean_cm": float(d.mean()), "low_cm": float(lo), "high_cm": float(hi)}


def _gap_cell(gap: dict | None) -> str:
    """A ``paired_gap`` as a table cell: '-' for none, '0 (the same points)' where the
    two methods' errors are equal on every object."""
    if gap is None:
        return "-"
    if gap["low_cm"] == gap["high_cm"] == 0.0:
        return "0 (the same points)"
    return f"{gap['mean_cm']:+.4f} ({gap['low_cm']:+.4f}, {gap['high_cm']:+.4f})"


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Runs Table II with command-line arguments ``argv`` (default: the process's)."""
    argv = argv_or_sys(argv)
    p = parser(__doc__, prog)
    add_runner_options(p, workers=0)
    args = p.parse_args(argv)
    runner = runner_from_args(args, args.out / "comparison.jsonl")
    res = run_evaluation(args, runner, list(METHODS), clutter=True)
    cv_cm, failures, chosen, details, total = {}, {}, {}, {}, 0
    for method in METHODS:
        cv = res["cv"][method]
        cv_cm[method] = float(
            100 * np.mean([cv["average"][t][e] for t in ("cylinder", "cuboid") for e in EFFECTORS])
        )
        cl, ch = res["clutter"][method], res["clutter_chosen"][method]
        failures[method], chosen[method], total = cl["failures"], ch["failures"], cl["total"]
        details[method] = {"cross_validation": cv, "clutter": cl, "clutter_chosen": ch}
        print(
            f"{method}: {cv_cm[method]:.3f} cm, clutter failures {cl['failures']}/{total}, "
            f"with the object chosen first {ch['failures']}/{total}"
        )
    ours = per_object_cm(res["cv"]["hier-feat"])
    gaps = {m: paired_gap(ours, per_object_cm(res["cv"][m])) for m in METHODS if m != "hier-feat"}
    lines = [
        "| | " + " | ".join(METHODS) + " |",
        "|---|" + "---|" * len(METHODS),
        "| single object: CV grasp position error (cm) | "
        + " | ".join(f"{cv_cm[m]:.3f} ({PAPER_CV_CM[m]})" for m in METHODS)
        + " |",
        f"| clutter: failed cases of {total} | "
        + " | ".join(f"{failures[m]} ({PAPER_CLUTTER[m]})" for m in METHODS)
        + " |",
        f"| clutter, the object chosen first: failed cases of {total} | "
        + " | ".join(str(chosen[m]) for m in METHODS)
        + " |",
        f"| single object: hier-feat minus this method, per held-out object (cm; 95 % "
        f"interval over the {len(ours)} objects) | "
        + " | ".join(_gap_cell(gaps.get(m)) for m in METHODS)
        + " |",
    ]
    md = (
        "Our results; the paper's Table II in parentheses. Clutter: the whole scene in one "
        "mask, as the paper's features saw it; the last row chooses the object region first "
        "by each model's conv-5 features (`selection.choose_object`, what `grasp_in_scene` "
        "and `hiergrasp predict` do in a scene without a target), then grasps it.\n\n"
        + "\n".join(lines)
    )
    result = {
        "single_object_cv_error_cm": cv_cm,
        "clutter_failures": failures,
        "clutter_failures_chosen": chosen,
        "clutter_total": total,
        "hier_feat_gap_cm": gaps,
        "paper": {"single_object_cv_error_cm": PAPER_CV_CM, "clutter_failures": PAPER_CLUTTER},
        "details": details,
        "ran_on": runner.where,
    }
    write(args, "comparison", result, md, command("comparison", argv, prog))
    return 0


if __name__ == "__main__":
    main()
