"""Table removal's plane fit: CPU time per frame against RANSAC's sample size and iterations,
and whether the settled plane stays the default's (issue 15: prediction's segmentation).

Reproduce:  .venv/bin/python benchmarks/bench_plane_fit.py [--dataset data/dev_s31.h5]
            [--frames 12] [--real ../shared/real_tabletop]
(needs a development dataset: '.venv/bin/hiergrasp dataset build --seed 31 --out
data/dev_s31.h5'; settings are chosen on development data only, never on a reported set)

For each setting of ``SegmentationConfig.ransac_points`` and ``ransac_iterations`` it fits
the candidate planes (``perception.segmentation.candidate_planes``) of ``--frames`` clutter
and ``--frames`` single-object frames of the dataset, and of every frame of the real
development sources (graspnet6dof_demo and m2t2_real under ``--real``, when it is there),
one after another in this process, and compares the planes with the default's: for each
frame, the largest change of a candidate plane (the normal's change, its norm times 1 m,
plus the offset's change, in mm; a frame whose number of candidates changes counts as
changed). A setting is only worth having where that stays under 0.1 mm (the benchmark
target's "locations within 0.1 mm"). Prints a Markdown table, one row per setting and
kind of frame.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.perception.segmentation import (
    SegmentationConfig,
    candidate_planes,
    segment_object,
)

SETTINGS = [(3000, 300), (6000, 300), (4000, 300), (2000, 300), (1500, 300), (1000, 300)]
"""(ransac_points, ransac_iterations); the first is the default."""


DEV_SOURCES = ("graspnet6dof_demo", "m2t2_real")
"""The real-frame benchmark's development sources (the others are held out)."""


def _fit(frame, cfg: SegmentationConfig):
    """(candidate planes, the support plane ``segment_object`` chooses, its object mask)."""
    seg = segment_object(frame, cfg)
    return candidate_planes(frame, cfg), seg.plane_C, seg.raw_mask


def _mm(p: np.ndarray, q: np.ndarray) -> float:
    return 1000 * float(np.linalg.norm(p[:3] - q[:3]) + abs(p[3] - q[3]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", default="data/dev_s31.h5")
    p.add_argument("--frames", type=int, default=12)
    p.add_argument("--real", type=Path, default=Path("../shared/real_tabletop"))
    args = p.parse_args()
    kinds: dict[str, list] = {}
    with GraspDataset.open(args.dataset) as ds:
        ids = (
            ds.select(split="clutter")[: args.frames]
            + ds.select(split="single")[::20][: args.frames]
        )
        kinds[f"renders ({args.dataset})"] = [ds[i].frame for i in ids]
    if args.real.is_dir():
        from drake_hiergrasp.real_frames import frame_dirs, read_real_frame

        folders = [d for d in frame_dirs(args.real) if d.parent.name in DEV_SOURCES]
        kinds["real, development sources"] = [read_real_frame(d) for d in folders]
    base = SegmentationConfig()
    assert (base.ransac_points, base.ransac_iterations) == SETTINGS[0]
    reference = {k: [_fit(f, base) for f in fs] for k, fs in kinds.items()}
    print("CPU time of this process, one frame after another\n")
    print(
        "| frames | RANSAC points | iterations | candidate planes, CPU per frame (ms) "
        "| support plane change, max (mm) | frames whose support plane moved over 0.1 mm "
        "| frames with other candidate planes | object mask pixels changed, max |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for kind, frames in kinds.items():
        for points, iterations in SETTINGS:
            cfg = dataclasses.replace(base, ransac_points=points, ransac_iterations=iterations)
            t0 = time.process_time()
            for f in frames:
                candidate_planes(f, cfg)
            ms = 1000 * (time.process_time() - t0) / len(frames)
            fits = [_fit(f, cfg) for f in frames]
            moved = [_mm(a[1], b[1]) for a, b in zip(fits, reference[kind])]
            other = sum(
                len(a[0]) != len(b[0]) or max(map(_mm, a[0], b[0])) > 0.1
                for a, b in zip(fits, reference[kind])
            )
            pixels = max(int((a[2] != b[2]).sum()) for a, b in zip(fits, reference[kind]))
            print(
                f"| {kind}, {len(frames)} | {points} | {iterations} | {ms:.1f} | "
                f"{max(moved):.3f} | {sum(m > 0.1 for m in moved)} | {other} | {pixels} |"
            )


if __name__ == "__main__":
    main()
