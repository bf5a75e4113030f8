"""Prints, per grasp type, how much more (or less) consistent the demonstrations are when
their grasp lines are turned onto the footprint's sides: the ratio of the anchors' summed
residuals snapped to unsnapped (``features.anchoring.learn_anchors``, which snaps at a ratio
up to ``SNAP_TOLERANCE``), for the whole dataset and for each leave-one-object-out fold.

Reproduce:  .venv/bin/python tools/snap_ratios.py --dataset data/r2_grasps.h5 [--type cuboid]

One dataset per run: the perception of each record is memoised by its record id.
"""

from __future__ import annotations

import argparse

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.features import anchoring
from drake_hiergrasp.features.learning import FeatureLearner
from drake_hiergrasp.features.model import FeatureConfig
from drake_hiergrasp.perception.backbones import make_backbone


def ratio(demos: list) -> float:
    """Summed residual of the snapped rules over the unsnapped ones (``learn_anchors``)."""
    config = anchoring.AnchorConfig()
    total = {}
    for snap in (False, True):
        _, spread = anchoring.fit_rules(demos, snap, config)
        total[snap] = sum(v for r in spread.values() for v in r.values())
    return total[True] / total[False]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--type", choices=("cuboid", "cylinder"), action="append")
    args = p.parse_args()
    learner = FeatureLearner(make_backbone("squeezenet1_1"), FeatureConfig())
    config = anchoring.AnchorConfig()
    print(f"snap when the ratio is at most {anchoring.SNAP_TOLERANCE}")
    for t in args.type or ("cuboid", "cylinder"):
        with GraspDataset.open(args.dataset) as ds:
            records = [ds[i] for i in ds.select(grasp_type=t, split="single")]
        demos = []
        for r in records:
            tracer = learner.tracer(r)
            pts = {"hand_frame": r.p_CH, "thumb_tip": r.p_CT, "index_tip": r.p_CI}
            ext = anchoring.perceived_extent(tracer.p, (r.p_CT + r.p_CI) / 2, config)
            mid = {anchoring.TIPS: (r.p_CT + r.p_CI) / 2}
            if ext is not None and anchoring.grasp_axes(pts, ext.up) is not None:
                demos.append((r.object_name, pts | mid, ext))  # as learn_anchors uses them
        print(f"{t}: all {len(demos)} records {ratio([(p, x) for _, p, x in demos]):.3f}")
        for held in sorted({n for n, _, _ in demos}):
            fold = [(p, x) for n, p, x in demos if n != held]
            print(f"  without {held}: {ratio(fold):.3f}")


if __name__ == "__main__":
    main()
