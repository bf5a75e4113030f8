"""Feature benchmarks, this code side by side with a base checkout in one run: prediction per
frame and where its time goes, learning from 60 records, cross-validation; and whether the
two give the same models, feature locations and grasp points. Prints a Markdown table.

Reproduce:  .venv/bin/python benchmarks/bench_features.py --base ../wt-base [--frames 10]
            [--cv] [--rounds 2] [--dataset data/r2_grasps.h5]
(needs data/r2_grasps.h5: '.venv/bin/hiergrasp dataset build'; ``--base`` is a checkout of
the commit to compare with, e.g. ``git worktree add --detach ../wt-base <commit>``; without
it only this code is measured)

Each side runs in its own process (``PYTHONPATH`` set to its checkout), alternating base and
this code ``--rounds`` times; a figure is the median over the rounds. Prediction is timed on
``--frames`` clutter frames after one warm-up frame, as wall time and as the process's CPU
time (steadier on a machine shared with other work); its breakdown times the steps of
``predict`` one by one, in CPU time (segmentation, crop and masked forward pass, the paths' layer-to-layer
gradients, the back-propagation to the image and the 3D location, voting and the checks).
Both sides predict with the model the base learned (so prediction is compared on one model;
``--own-models``: each with its own, as a model carries its perception settings); the models
each side learns are compared feature by feature and offset by offset.
Learning and prediction use one torch thread per process, learning ``--workers`` processes.

Table removal fits its planes with open3d's RANSAC, which does not give the same plane to
the last digit from run to run on every frame; ``--rounds 2`` also compares the base with
itself, the floor for any comparison with it.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _cpu() -> float:
    """CPU seconds of this process and its finished children (learning's workers)."""
    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def _model_summary(model) -> dict:
    return {
        e: {
            "features": [list(map(int, f)) for f in em.features],
            "offsets_T": np.nan_to_num(em.offsets_T, nan=1e9).tolist(),
        }
        for e, em in model.effectors.items()
    } | {"conv5": list(map(int, model.conv5))}


def _breakdown(model, net, frame) -> dict:
    """The steps of ``predict``, timed one by one (CPU seconds of this process: on a machine
    shared with other work, wall times mostly measure the wait for a core)."""
    from drake_hiergrasp.features import windowed

    try:  # the package's layout since learning was split in three; a base may predate it
        from drake_hiergrasp.features.prediction import _locate_votes, grasp_points
    except ImportError:
        from drake_hiergrasp.features.learning import _locate_votes, grasp_points
    from drake_hiergrasp.features.plausibility import object_points, sanity_check
    from drake_hiergrasp.features.tracing import Tracer
    from drake_hiergrasp.perception.masked_cnn import perceive
    from drake_hiergrasp.perception.segmentation import segment_object

    t = {}
    t0 = time.process_time()
    seg = segment_object(frame, model.perception.segmentation)
    t["segmentation"] = time.process_time() - t0
    kept = {}

    def forward(x, mask):
        kept["wb"] = windowed.WindowedBackprop(
            net, x, mask, net.role_indices[2], keep=net.role_indices
        )
        return kept["wb"].activations

    t0 = time.process_time()
    p = perceive(frame, net, model.perception, segmentation=seg, forward=forward)
    t["crop and masked forward"] = time.process_time() - t0
    tracer = Tracer(net, p, locate_at=model.config.locate_at)
    tracer._wb = kept["wb"]
    t0 = time.process_time()
    ends = [tracer.feature_end(tuple(f)) for em in model.effectors.values() for f in em.features]
    t["tracing: paths conv-5 to conv-3"] = time.process_time() - t0
    t0 = time.process_time()
    tracer.prefetch(ends)
    t["tracing: back to the image, 3D location"] = time.process_time() - t0
    t0 = time.process_time()
    votes = _locate_votes(model, net, tracer)
    try:
        points = grasp_points(model, votes)
        pts = object_points(frame.depth, frame.K, seg.raw_mask)
        sanity_check(points, seg.plane_C, pts, None, (frame.depth, frame.K, seg.raw_mask))
    except Exception:  # noqa: BLE001 - a frame without a grasp still counts its time
        pass
    t["voting and checks"] = time.process_time() - t0
    return t


def measure(args) -> dict:
    """This checkout's figures (run in a child process by ``main``)."""
    import torch

    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.learning import FeatureLearner, LearningError

    try:  # the package's layout since learning was split in three; a base may predate it
        from drake_hiergrasp.features.model import FeatureConfig
        from drake_hiergrasp.features.prediction import predict
    except ImportError:
        from drake_hiergrasp.features.learning import FeatureConfig, predict
    from drake_hiergrasp.features.model_io import load_model, save_model
    from drake_hiergrasp.features.parallel import one_torch_thread
    from drake_hiergrasp.perception.backbones import make_backbone

    torch.set_num_threads(2)
    net = make_backbone()
    ds = GraspDataset.open(args.dataset)
    out: dict = {}
    train = [ds[i] for i in ds.select(grasp_type=args.type, split="single")]
    c0, t0 = _cpu(), time.perf_counter()
    model = FeatureLearner(net, FeatureConfig(), workers=args.workers).learn(train)
    out["learn_s"], out["learn_cpu_s"] = time.perf_counter() - t0, _cpu() - c0
    out["model"] = _model_summary(model)
    if args.save_model:
        save_model(model, args.save_model)
    if args.use_model:
        model = load_model(args.use_model)

    test = [ds[i] for i in ds.select(grasp_type=args.type, split="clutter")][: args.frames + 1]
    wall, cpu, preds = [], [], {}
    for k, r in enumerate(test):
        c0, t0 = time.process_time(), time.perf_counter()
        try:
            g = predict(model, net, r.frame)
            preds[r.record_id] = {
                "points": {e: v.tolist() for e, v in g.points_C.items()},
                "votes": {
                    e: [[list(map(int, v.feature)), v.p_C.tolist()] for v in vs]
                    for e, vs in g.votes.items()
                },
            }
        except LearningError as e:
            preds[r.record_id] = {"error": str(e)}
        if k > 0:  # the first frame warms up
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    out["predict_ms"], out["predict_cpu_ms"] = 1000 * np.median(wall), 1000 * np.median(cpu)
    out["predictions"] = preds
    steps: dict = {}
    with one_torch_thread():
        for r in test[1:]:
            for name, s in _breakdown(model, net, r.frame).items():
                steps.setdefault(name, []).append(s)
    out["steps_ms"] = {k: 1000 * float(np.median(v)) for k, v in steps.items()}

    if args.cv:
        from drake_hiergrasp.features.evaluation import Evaluator

        ev = Evaluator(ds, net, FeatureConfig(), progress=False)
        c0, t0 = _cpu(), time.perf_counter()
        res = ev.cross_validation("hier-feat")
        out["cv_s"], out["cv_cpu_s"] = time.perf_counter() - t0, _cpu() - c0
        out["cv_average"] = res["average"]
    return out


def _compare_predictions(a: dict, b: dict) -> dict:
    """Same fired features, their largest location difference (mm) and the largest grasp
    point difference (mm), over the frames both predicted."""
    same_outcome, same_feats, loc, pts = 0, 0, 0.0, 0.0
    for rid, pa in a.items():
        pb = b.get(rid)
        if pb is None:
            continue
        if ("error" in pa) != ("error" in pb):
            continue
        same_outcome += 1
        if "error" in pa:
            same_feats += pa["error"] == pb["error"]
            continue
        fa = {e: [tuple(f) for f, _ in v] for e, v in pa["votes"].items()}
        fb = {e: [tuple(f) for f, _ in v] for e, v in pb["votes"].items()}
        if fa != fb:
            continue
        same_feats += 1
        for e in pa["votes"]:
            for (_, p), (_, q) in zip(pa["votes"][e], pb["votes"][e]):
                loc = max(loc, 1000 * float(np.linalg.norm(np.subtract(p, q))))
            pts = max(
                pts, 1000 * float(np.linalg.norm(np.subtract(pa["points"][e], pb["points"][e])))
            )
    return {
        "frames": len(a),
        "same_outcome": same_outcome,
        "same_features": same_feats,
        "max_location_mm": loc,
        "max_point_mm": pts,
    }


def _compare_models(a: dict, b: dict) -> str:
    if a["conv5"] != b["conv5"]:
        return "different conv-5 filters"
    worst = 0.0
    for e in a:
        if e == "conv5":
            continue
        if a[e]["features"] != b[e]["features"]:
            return f"different {e} features"
        worst = max(worst, float(np.max(np.abs(np.subtract(a[e]["offsets_T"], b[e]["offsets_T"])))))
    return f"identical features, offsets within {1000 * worst:.4f} mm"


def _run(checkout: Path, args, extra: list[str]) -> dict:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as fh:
        path = fh.name
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", path] + extra
    for k in ("dataset", "frames", "workers", "type"):
        cmd += [f"--{k}", str(getattr(args, k))]
    if args.cv:
        cmd.append("--cv")
    env = dict(os.environ, PYTHONPATH=str(checkout))
    subprocess.run(cmd, check=True, env=env, cwd=Path.cwd())
    result = json.loads(Path(path).read_text())
    os.unlink(path)
    return result


def main() -> None:
    from drake_hiergrasp.features.parallel import default_workers

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", default="data/r2_grasps.h5")
    p.add_argument("--base", type=Path, help="checkout of the code to compare with")
    p.add_argument("--frames", type=int, default=10)
    p.add_argument("--workers", type=int, default=default_workers())
    p.add_argument("--type", default="cuboid", help="grasp type learned and predicted")
    p.add_argument("--cv", action="store_true", help="also the 12-fold cross-validation")
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument(
        "--own-models",
        action="store_true",
        help="each side predicts with the model it learned (a model carries its perception "
        "settings, so the base's model would run the base's table removal on this side)",
    )
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--save-model", help=argparse.SUPPRESS)
    p.add_argument("--use-model", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        Path(args.child).write_text(json.dumps(measure(args)))
        return
    here = Path(__file__).resolve().parents[1]
    sides = {"base": args.base, "this": here} if args.base else {"this": here}
    runs: dict = {k: [] for k in sides}
    with tempfile.TemporaryDirectory() as tmp:
        shared = str(Path(tmp) / "model.npz")
        for _ in range(args.rounds):
            for name, checkout in sides.items():
                first = not Path(shared).exists()
                extra = ["--save-model", shared] if first else ["--use-model", shared]
                if args.own_models:
                    extra = []
                runs[name].append(_run(checkout, args, extra))
    rows = []

    def fig(key, label, target="", fmt="{:.0f}", sub=None):
        vals = {
            k: float(np.median([r[key][sub] if sub else r[key] for r in v]))
            for k, v in runs.items()
        }
        ratio = f"{vals['base'] / vals['this']:.2f}x" if "base" in vals else ""
        rows.append((label, *(fmt.format(vals[k]) for k in sides), ratio, target))

    fig("predict_ms", "prediction, 640x480 frame, median wall (ms)", "<= 100")
    fig("predict_cpu_ms", "prediction, median CPU time (ms)")
    for step in runs["this"][0]["steps_ms"]:
        fig("steps_ms", f"  {step}, CPU (ms)", sub=step)
    fig(
        "learn_s",
        f"learning from {len(runs['this'][0]['model']['hand_frame']['offsets_T'][0])} "
        "records, wall (s)",
        "<= 12",
        "{:.1f}",
    )
    fig("learn_cpu_s", "learning, CPU time of all processes (s)", "", "{:.1f}")
    if args.cv:
        fig("cv_s", "cross-validation, 12 folds, wall (s)", "<= 60")
        fig("cv_cpu_s", "cross-validation, CPU time of all processes (s)")
    head = " | ".join(sides)
    print(
        f"dataset {args.dataset}, {args.type}, learning workers {args.workers}, "
        f"{args.rounds} round(s), median\n"
    )
    print(f"| benchmark | {head} | speed-up | target |\n|---|{'---|' * len(sides)}---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    if "base" in runs:
        print()
        b, t = runs["base"], runs["this"]
        for i in range(args.rounds):
            c = _compare_predictions(b[i]["predictions"], t[i]["predictions"])
            print(
                f"round {i + 1}: this vs base, {c['same_features']} of {c['frames']} frames "
                f"with the same fired features (or the same no-grasp); locations within "
                f"{c['max_location_mm']:.4f} mm, grasp points within {c['max_point_mm']:.4f} mm;"
                f" model: {_compare_models(b[i]['model'], t[i]['model'])}"
            )
        for i in range(1, args.rounds):
            c = _compare_predictions(b[0]["predictions"], b[i]["predictions"])
            print(
                f"base round 1 vs round {i + 1}: {c['same_features']} of {c['frames']} frames "
                f"the same; locations within {c['max_location_mm']:.4f} mm, grasp points "
                f"within {c['max_point_mm']:.4f} mm; model: "
                f"{_compare_models(b[0]['model'], b[i]['model'])}"
            )
        if args.cv:
            for i in range(args.rounds):
                d = max(
                    abs(b[i]["cv_average"][ty][e] - t[i]["cv_average"][ty][e])
                    for ty in b[i]["cv_average"]
                    for e in b[i]["cv_average"][ty]
                    if e != "no_grasp"
                )
                print(
                    f"round {i + 1}: cross-validation mean errors differ by at most "
                    f"{1000 * d:.4f} mm"
                )


if __name__ == "__main__":
    main()
