"""What each change to the training renders buys on the real-frame benchmark (issue 12).

Reproduce:  .venv/bin/python experiments/real_frames_ablation.py
       (or .venv/bin/hiergrasp evaluate real-frames-ablation [options])
(needs ../shared/real_tabletop; builds one single-object dataset per variant under
data/ablation/, about 5-10 minutes each, kept for reruns)

Variants of the dataset generator's realism switches (``DatasetConfig``): every change
off (the renders as they were), every change on (the default), and the default with one
change off at a time. Each variant: the 120 single-object records of the training objects
(seed 2017), one hier-feat model per grasp type, the real-frame benchmark
(``experiments/real_frames.py``). The variants and the benchmark's settings were fixed
before any of these runs; nothing is chosen on them.

Writes experiments/results/real_frames_ablation.{json,md}.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from drake_hiergrasp.experiments.common import argv_or_sys, command, commit, parser, write
from drake_hiergrasp.experiments.real_frames import DATA, marked_targets
from drake_hiergrasp.real_frames import GRASP_TYPES, real_targets, run_benchmark, summarize


def variants():
    from drake_hiergrasp.dataset.generate import DatasetConfig, without_realism

    base = DatasetConfig(clutter_per_type=0, novel_per_object=0)
    r = dataclasses.replace
    return {
        "renders as before (all off)": without_realism(base),
        "all on (default)": base,
        "without depth faults": r(base, depth_noise=r(base.depth_noise, enabled=False)),
        "without camera randomisation": r(base, camera=r(base.camera, enabled=False)),
        "without table, room and exposure": r(
            base,
            appearance=r(
                base.appearance, table_textures=[], background=False, room=False, exposure=False
            ),
        ),
        "without varied object textures": r(base, object_textures="labels"),
    }


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Runs the ablation with command-line arguments ``argv`` (default: the process's)."""
    argv = argv_or_sys(argv)
    p = parser(__doc__, prog)
    p.add_argument(
        "--data", type=Path, default=DATA, help=f"the real_tabletop folder (default: {DATA})"
    )
    p.add_argument("--datasets", type=Path, default=Path("data/ablation"))
    p.add_argument("--only", nargs="*", default=None, help="run these variants only")
    args = p.parse_args(argv)
    import torch

    from drake_hiergrasp.dataset.generate import generate
    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.learning import FeatureLearner
    from drake_hiergrasp.features.model import FeatureConfig
    from drake_hiergrasp.perception.backbones import make_backbone

    code = commit()  # the code this run imports, whatever is committed meanwhile
    torch.set_num_threads(2)
    net = make_backbone(args.backbone)
    targets = real_targets(args.data, marked_targets())
    results = {}
    for k, (name, config) in enumerate(variants().items()):
        if args.only and name not in args.only:
            continue
        path = args.datasets / f"variant_{k}.h5"
        meta = path.with_suffix(".json")
        want = json.dumps(dataclasses.asdict(config), sort_keys=True, default=str)
        if not path.exists() or not meta.exists() or meta.read_text() != want:
            print(f"building {path} ({name}) ...", flush=True)
            path.unlink(missing_ok=True)
            generate(config, path)
            meta.write_text(want)
        t0 = time.perf_counter()
        models = {}
        with GraspDataset.open(path) as ds:
            for t in GRASP_TYPES:
                records = [ds[i] for i in ds.select(grasp_type=t, split="single")]
                learner = FeatureLearner(net, FeatureConfig(locate_at=args.locate_at))
                models[t] = learner.learn(records)
        rows = run_benchmark(targets, models, net, args.data)
        s = summarize(rows)
        s["seconds"] = time.perf_counter() - t0
        results[name] = s
        print(name, s["plausible"], s["plausible_held_out"], flush=True)
    lines = [
        f"Real-frame benchmark by training-render variant (commit {code}); plausible "
        "fraction of the targets, all sources and held-out sources only (deepim_demo, uoc_demo, "
        "osd_uoais); mean tip error on the posed deepim_demo targets with a grasp.",
        "",
        "| training renders | cuboids | cylinders | cuboids (held out) | cylinders (held out) | "
        "tip error (cm) | type chosen right |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, s in results.items():
        pl, ho = s["plausible"], s["plausible_held_out"]
        te = s["mean_tip_error_cm"]
        tc = s["type_choice_correct"]
        lines.append(
            f"| {name} | {100 * pl['cuboid']:.0f} % | {100 * pl['cylinder']:.0f} % | "
            f"{100 * ho['cuboid']:.0f} % | {100 * ho['cylinder']:.0f} % | "
            f"{'-' if te is None else f'{te:.2f}'} | {'-' if tc is None else f'{100 * tc:.0f} %'} |"
        )
    out = {
        "commit": code,
        "variants": {n: {k: v for k, v in s.items() if k != "targets"} for n, s in results.items()},
        "dataset_seed": 2017,
    }
    out["mean_plausible"] = {
        n: float(np.mean(list(s["plausible"].values()))) for n, s in results.items()
    }
    write(
        args,
        "real_frames_ablation",
        out,
        "\n".join(lines),
        command("real_frames_ablation", argv, prog),
    )
    return 0


if __name__ == "__main__":
    main()
