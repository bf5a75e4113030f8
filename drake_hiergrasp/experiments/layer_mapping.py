"""Which SqueezeNet layers should play conv-3 / conv-4 / conv-5? Cross-validation per mapping.

Reproduce:  .venv/bin/python experiments/layer_mapping.py
       (or .venv/bin/hiergrasp evaluate layer-mapping [options])
(needs data/r2_grasps.h5; paths end at fire3 for speed, which gives the same accuracy as
ending them at the image, see README)

Writes experiments/results/layer_mapping.{json,md}: the Table I averages of hier-feat for
each mapping.
"""

from __future__ import annotations

import torch

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.experiments.common import argv_or_sys, command, parser, write
from drake_hiergrasp.features.evaluation import Evaluator
from drake_hiergrasp.features.model import EFFECTORS, FeatureConfig
from drake_hiergrasp.perception.backbones import make_backbone

MAPPINGS = [
    ("fire7", "fire8", "fire9"),
    ("fire6", "fire7", "fire8"),
    ("fire5", "fire7", "fire9"),
    ("fire6", "fire8", "fire9"),
]


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Runs the layer-mapping comparison with command-line arguments ``argv``."""
    argv = argv_or_sys(argv)
    p = parser(__doc__, prog)
    p.set_defaults(locate_at="fire3")
    args = p.parse_args(argv)
    torch.set_num_threads(2)
    ds = GraspDataset.open(args.dataset)
    rows, results = [], {}
    for roles in MAPPINGS:
        ev = Evaluator(
            ds,
            make_backbone(args.backbone, roles=roles),
            FeatureConfig(locate_at=args.locate_at),
            progress=False,
        )
        cv = ev.cross_validation("hier-feat")
        key = "/".join(roles)
        results[key] = cv["average"]
        a = cv["average"]
        rows.append(
            f"| {key} | "
            + " | ".join(f"{100 * a[t][e]:.2f}" for t in ("cylinder", "cuboid") for e in EFFECTORS)
            + f" | {cv['seconds']:.0f} |"
        )
        print(rows[-1], flush=True)
    head = (
        "| conv-3/conv-4/conv-5 | cyl hand | cyl thumb | cyl index | cub hand | "
        "cub thumb | cub index | seconds |\n|---|---|---|---|---|---|---|---|"
    )
    md = (
        "Hier-feat leave-one-object-out cross-validation error (cm) per layer mapping "
        f"(paths end at {args.locate_at}).\n\n" + head + "\n" + "\n".join(rows)
    )
    write(
        args,
        "layer_mapping",
        {"averages": results},
        md,
        command("layer_mapping", argv, prog),
    )
    return 0


if __name__ == "__main__":
    main()
