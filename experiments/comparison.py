"""Paper Table II: hier-feat against baseline, indv-filter, conv5-filter and conv5-max.

Reproduce:  .venv/bin/python experiments/comparison.py
(needs data/r2_grasps.h5: '.venv/bin/hiergrasp dataset build')

Single object: the cross-validation average grasp position error (cm), averaged over the
three end effectors and both object types. Clutter: train on all 60 single-object records of
a type, test on its 12 cluttered scenes; a case fails unless thumb and index errors are both
below 5 cm and the hand-frame error below 10 cm. Writes
experiments/results/comparison.{json,md}.
"""

import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _common import evaluator, parser, write  # noqa: E402

from drake_hiergrasp.features.learning import METHODS  # noqa: E402
from drake_hiergrasp.features.model import EFFECTORS  # noqa: E402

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


def main() -> None:
    args = parser(__doc__).parse_args()
    ev = evaluator(args)
    cv_cm, failures, details, total = {}, {}, {}, 0
    for method in METHODS:
        cv = ev.cross_validation(method)
        cv_cm[method] = float(
            100 * np.mean([cv["average"][t][e] for t in ("cylinder", "cuboid") for e in EFFECTORS])
        )
        cl = ev.clutter(method)
        failures[method], total = cl["failures"], cl["total"]
        details[method] = {"cross_validation": cv, "clutter": cl}
        print(f"{method}: {cv_cm[method]:.3f} cm, clutter failures {cl['failures']}/{total}")
    lines = [
        "| | " + " | ".join(METHODS) + " |",
        "|---|" + "---|" * len(METHODS),
        "| single object: CV grasp position error (cm) | "
        + " | ".join(f"{cv_cm[m]:.3f} ({PAPER_CV_CM[m]})" for m in METHODS)
        + " |",
        f"| clutter: failed cases of {total} | "
        + " | ".join(f"{failures[m]} ({PAPER_CLUTTER[m]})" for m in METHODS)
        + " |",
    ]
    md = "Our results; the paper's Table II in parentheses.\n\n" + "\n".join(lines)
    result = {
        "single_object_cv_error_cm": cv_cm,
        "clutter_failures": failures,
        "clutter_total": total,
        "paper": {"single_object_cv_error_cm": PAPER_CV_CM, "clutter_failures": PAPER_CLUTTER},
        "details": details,
    }
    cmd = "python experiments/comparison.py " + " ".join(sys.argv[1:])
    write(args, "comparison", result, md, cmd.strip())


if __name__ == "__main__":
    main()
