"""Paper Table I: leave-one-object-out cross-validation of hierarchical-feature grasp points.

Reproduce:  .venv/bin/python experiments/cross_validation.py
       (or .venv/bin/hiergrasp evaluate cv [options])
(needs data/r2_grasps.h5: '.venv/bin/hiergrasp dataset build')

For each of the 12 training objects: learn from the 50 single-object records of the other
five objects of its type, predict on its 10 records, and measure the distance (m) of the
predicted thumb tip, index tip and hand frame from the demonstrated ones.
Writes experiments/results/cross_validation.{json,md}.
"""

from __future__ import annotations

import numpy as np

from drake_hiergrasp.experiments.common import argv_or_sys, command, parser, run_evaluation, write
from drake_hiergrasp.jobs import add_runner_options, runner_from_args

PAPER = {
    "cylinder": {"thumb_tip": 0.0163, "index_tip": 0.0150, "hand_frame": 0.0240},
    "cuboid": {"thumb_tip": 0.0100, "index_tip": 0.0168, "hand_frame": 0.0213},
}


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Runs Table I with command-line arguments ``argv`` (default: the process's)."""
    argv = argv_or_sys(argv)
    p = parser(__doc__, prog)
    add_runner_options(p, workers=0)
    args = p.parse_args(argv)
    runner = runner_from_args(args, args.out / "cross_validation.jsonl")
    res = run_evaluation(args, runner, ["hier-feat"])["cv"]["hier-feat"]
    res["ran_on"] = runner.where
    lines = [
        "| object | type | thumb tip (cm) | index tip (cm) | hand frame (cm) | no grasp | "
        "hand from tips (cm) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in res["per_object"].items():
        lines.append(
            f"| {name} | {r['type']} | {100 * r['thumb_tip']:.2f} | "
            f"{100 * r['index_tip']:.2f} | {100 * r['hand_frame']:.2f} | "
            f"{r['no_grasp']} of {r['records']} | {100 * r.get('hand_from_tips', np.nan):.2f} |"
        )
    for t in ("cylinder", "cuboid"):
        a, p = res["average"][t], PAPER[t]
        lines.append(
            f"| **average {t}s** | | **{100 * a['thumb_tip']:.2f}** "
            f"({100 * p['thumb_tip']:.2f}) | **{100 * a['index_tip']:.2f}** "
            f"({100 * p['index_tip']:.2f}) | **{100 * a['hand_frame']:.2f}** "
            f"({100 * p['hand_frame']:.2f}) | {a['no_grasp']} | "
            f"**{100 * a.get('hand_from_tips', np.nan):.2f}** |"
        )
    md = (
        "Leave-one-object-out cross-validation, mean position error; the paper's Table I in "
        f"parentheses. {res['seconds']:.0f} s on this machine. The last column is not the "
        "paper's: the hand placed from the predicted thumb and index tips and the "
        "demonstrations' mean hand placement (the grasp trials' arm target with "
        "`--hand-from-tips 1`).\n\n" + "\n".join(lines)
    )
    write(
        args,
        "cross_validation",
        res | {"paper": PAPER},
        md,
        command("cross_validation", argv, prog),
    )
    return 0


if __name__ == "__main__":
    main()
