"""Table removal's plane fit: CPU time per frame against RANSAC's sample size and iterations,
and whether the settled plane stays the default's (issue 15: prediction's segmentation).

Reproduce:  .venv/bin/python benchmarks/bench_plane_fit.py [--dataset data/r2_grasps.h5]
            [--frames 12]
(needs the dataset: '.venv/bin/hiergrasp dataset build')

For each setting of ``SegmentationConfig.ransac_points`` and ``ransac_iterations`` it fits
the candidate planes (``perception.segmentation.candidate_planes``) of ``--frames`` clutter
and ``--frames`` single-object frames, one after another in this process, and compares the
largest plane with the default's: the normal's change (its norm, times 1 m) plus the
offset's change, in mm. A setting is only worth having where that stays under 0.1 mm (the
benchmark target's "locations within 0.1 mm"). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.perception.segmentation import SegmentationConfig, candidate_planes

SETTINGS = [(6000, 300), (6000, 150), (6000, 100), (3000, 300), (3000, 150), (2000, 300)]
"""(ransac_points, ransac_iterations); the first is the default."""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", default="data/r2_grasps.h5")
    p.add_argument("--frames", type=int, default=12)
    args = p.parse_args()
    with GraspDataset.open(args.dataset) as ds:
        ids = (
            ds.select(split="clutter")[: args.frames]
            + ds.select(split="single")[::20][: args.frames]
        )
        frames = [ds[i].frame for i in ids]
    base = SegmentationConfig()
    assert (base.ransac_points, base.ransac_iterations) == SETTINGS[0]
    reference = [candidate_planes(f, base)[0] for f in frames]  # and a warm-up
    print(f"{len(frames)} frames of {args.dataset}, CPU time of this process\n")
    print(
        "| RANSAC points | iterations | candidate planes, CPU per frame (ms) | largest plane's change, max (mm) | frames changed over 0.1 mm |"
    )
    print("|---|---|---|---|---|")
    for points, iterations in SETTINGS:
        cfg = dataclasses.replace(base, ransac_points=points, ransac_iterations=iterations)
        t0 = time.process_time()
        planes = [candidate_planes(f, cfg)[0] for f in frames]
        ms = 1000 * (time.process_time() - t0) / len(frames)
        change = [
            1000 * (np.linalg.norm(a[:3] - b[:3]) + abs(a[3] - b[3]))
            for a, b in zip(planes, reference)
        ]
        print(
            f"| {points} | {iterations} | {ms:.1f} | {max(change):.3f} | "
            f"{sum(c > 0.1 for c in change)} of {len(frames)} |"
        )


if __name__ == "__main__":
    main()
