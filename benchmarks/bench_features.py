"""Feature benchmarks: prediction per frame, learning from 60 records, fast vs reference
tracing (side by side, same run). Prints a Markdown table.

Reproduce:  .venv/bin/python benchmarks/bench_features.py [--locate-at image] [--frames 10]
            [--workers N]
(needs data/r2_grasps.h5: '.venv/bin/hiergrasp dataset build')

Learning and prediction run with one torch thread per process whatever the caller's
setting (see ``FeatureLearner.learn``); learning spreads the records over ``--workers``
processes (default: one per core). The fast path and the reference loop are timed side by
side with one thread, each after a warm-up, on the same perceived frame.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.features.learning import FeatureLearner
from drake_hiergrasp.features.model import EFFECTORS, FeatureConfig
from drake_hiergrasp.features.parallel import default_workers, one_torch_thread
from drake_hiergrasp.features.prediction import predict
from drake_hiergrasp.features.tracing import Tracer, reference_trace
from drake_hiergrasp.perception.backbones import make_backbone
from drake_hiergrasp.perception.masked_cnn import perceive


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="data/r2_grasps.h5")
    parser.add_argument("--locate-at", default="image")
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--workers", type=int, default=default_workers())
    args = parser.parse_args()
    torch.set_num_threads(2)
    net = make_backbone()
    ds = GraspDataset.open(args.dataset)
    cfg = FeatureConfig(locate_at=args.locate_at)
    rows = []

    train = [ds[i] for i in ds.select(grasp_type="cuboid", split="single")]
    t0 = time.perf_counter()
    model = FeatureLearner(net, cfg, workers=args.workers).learn(train)
    learn_s = time.perf_counter() - t0
    rows.append(("learning from 60 records (s)", f"{learn_s:.1f}", "< 60"))

    test = [ds[i] for i in ds.select(grasp_type="cuboid", split="clutter")][: args.frames]
    times = []
    for r in test:
        t0 = time.perf_counter()
        predict(model, net, r.frame)
        times.append(time.perf_counter() - t0)
    rows.append(
        ("prediction on one 640x480 frame, median (ms)", f"{1000 * np.median(times):.0f}", "< 250")
    )

    # Fast path vs the reference loop on the same features (the kept ones, as at test time):
    # the fast path as prediction runs it (a fresh tracer: its forward pass, the paths,
    # then the located ends in batches), the reference one full pass per step.
    feats = list(dict.fromkeys(tuple(f) for e in EFFECTORS for f in model.effectors[e].features))
    p = perceive(test[0].frame, net)

    def fast_path():
        tracer = Tracer(net, p, locate_at="image")
        tracer.prefetch([tracer.path_end(f) for f in feats])
        return [tracer.trace(f) for f in feats]

    with one_torch_thread():
        fast_path(), reference_trace(net, p, feats[0])  # warm-up
        t0 = time.perf_counter()
        fast = fast_path()
        fast_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        ref = [reference_trace(net, p, f) for f in feats]
        ref_s = time.perf_counter() - t0
    same = all(
        a.unit == b.unit
        and (
            (a.p_C is None and b.p_C is None)
            or (a.p_C is not None and b.p_C is not None and np.allclose(a.p_C, b.p_C, atol=1e-5))
        )
        for a, b in zip(fast, ref)
    )
    rows.append((f"tracing {len(feats)} features: reference loop (ms)", f"{1000 * ref_s:.0f}", ""))
    rows.append((f"tracing {len(feats)} features: fast path (ms)", f"{1000 * fast_s:.0f}", ""))
    rows.append(
        (
            "fast-path speed-up (same units and locations to 0.01 mm: "
            + ("yes" if same else "NO")
            + ")",
            f"{ref_s / fast_s:.1f}x",
            ">= 3x",
        )
    )

    cv = Path("experiments/results/cross_validation.json")
    if cv.exists():
        rows.append(
            (
                "full cross-validation, 12 folds (s)",
                f"{json.loads(cv.read_text())['seconds']:.0f}",
                "< 600",
            )
        )
    print(
        f"locate_at = {args.locate_at}, learning workers = {args.workers}, torch threads = "
        f"{torch.get_num_threads()} (learning and prediction: 1 per process)\n"
    )
    print("| benchmark | measured | target |\n|---|---|---|")
    for name, value, target in rows:
        print(f"| {name} | {value} | {target} |")


if __name__ == "__main__":
    main()
