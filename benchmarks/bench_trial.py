"""Grasp-trial speed: realtime factor of one simulated trial (perception excluded) and the
perception time at its start, for plant time steps side by side in one run.

Reproduce:  .venv/bin/python benchmarks/bench_trial.py [--steps 0.002 0.005]
(needs data/r2_grasps.h5 and data/models/{cylinder,cuboid}.npz: run
experiments/grasp_trials.py once, or 'hiergrasp train')
"""

from __future__ import annotations

import argparse

import torch

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.features.model_io import load_model
from drake_hiergrasp.perception.backbones import make_backbone
from drake_hiergrasp.scene.objects import load_object_set
from drake_hiergrasp.trials import TrialConfig, placed_object, run_trial


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", default="data/r2_grasps.h5")
    p.add_argument("--models-dir", default="data/models")
    p.add_argument("--steps", type=float, nargs="+", default=[0.002, 0.005])
    p.add_argument("--records", type=int, nargs="+", default=[0, 25], help="novel records")
    args = p.parse_args()
    torch.set_num_threads(2)
    net = make_backbone()
    specs = load_object_set("novel")
    ds = GraspDataset.open(args.dataset)
    novel = ds.select(split="novel")
    rows = []
    for k in args.records:
        r = ds[novel[k]]
        model = load_model(f"{args.models_dir}/{r.object_type}.npz")
        for dt in args.steps:
            cfg = TrialConfig(
                object_name=r.object_name,
                pose=placed_object(specs[r.object_name], r.X_WO),
                time_step=dt,
            )
            res = run_trial(cfg, model, net)
            rows.append((r.record_id, dt, res.realtime_factor, res.perception_time, res.success))
    print("| record | time step (s) | realtime factor | perception (s) | success |")
    print("|---|---|---|---|---|")
    for rec, dt, rtf, pt, ok in rows:
        print(f"| {rec} | {dt} | {rtf:.2f} | {pt:.2f} | {ok} |")


if __name__ == "__main__":
    main()
