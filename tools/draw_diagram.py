"""Draws the grasp trial's Drake diagram for docs/ARCHITECTURE.md.

Reproduce:  .venv/bin/python tools/draw_diagram.py [--depth 2] [--out docs/grasp_diagram.png]

Builds the hier-feat trial diagram (station + generator + sequenced controller) with the
cylinder model learned from a few
records of the dataset (the picture does not depend on the model), takes Drake's ``GetGraphvizString`` and renders it with
Graphviz's ``dot`` (``apt-get install graphviz``); writes the ``.dot`` beside the picture.
Needs a dataset (``--dataset``; 'hiergrasp dataset build --small' makes one quickly).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", default="data/r2_grasps_paper.h5")
    p.add_argument("--depth", type=int, default=2, help="how many diagram levels to open")
    p.add_argument("--out", type=Path, default=Path("docs/grasp_diagram.png"))
    args = p.parse_args(argv)
    if shutil.which("dot") is None:
        sys.exit("Graphviz's 'dot' is not installed: apt-get install graphviz")

    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.learning import FeatureLearner
    from drake_hiergrasp.perception.backbones import make_backbone
    from drake_hiergrasp.trials import TrialConfig, build_grasp_diagram

    net = make_backbone()
    with GraspDataset.open(args.dataset) as ds:
        records = [ds[i] for i in ds.select(split="single", grasp_type="cylinder")[:6]]
    model = FeatureLearner(net).learn(records)
    built = build_grasp_diagram(TrialConfig(object_name="tumbler"), model, net)
    dot = built.diagram.GetGraphvizString(max_depth=args.depth)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".dot").write_text(dot)
    subprocess.run(
        ["dot", "-Tpng", "-Gdpi=80", "-o", str(args.out)], input=dot.encode(), check=True
    )
    print(f"wrote {args.out} and {args.out.with_suffix('.dot')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
