"""The real-frame benchmark: hier-feat grasp points on real RGB-D table tops (issue 12).

Reproduce:  .venv/bin/python experiments/real_frames.py
       (or .venv/bin/hiergrasp evaluate real-frames [options])
(needs data/r2_grasps.h5, '.venv/bin/hiergrasp dataset build', and ../shared/real_tabletop)

One hier-feat model per grasp type is learned from all 60 single-object rendered records
of that type (or read from --models-dir). Every cuboid and cylinder standing on a table in
the 22 real frames is a target (objects in masks and labels; hand-marked boxes in
real_frames_targets.json, next to this module, where a source has no masks). Each target
is grasped with the model of its type (the target given as its mask or box), judged by the
plausibility check, and, where an estimated pose exists (deepim_demo), compared with the
dataset's grasp rule applied to the posed box or cylinder. Both models are also offered,
to measure how often the conv-5 scores pick the right grasp type; and frames of 1280 px
are run again at half resolution to measure how far the grasp moves.

Development sources (anything tuned, tuned on these only): graspnet6dof_demo, m2t2_real.
Held out: deepim_demo, uoc_demo, osd_uoais.

Writes experiments/results/real_frames.{json,md} and real_frames/<source>_<frame>.png.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from drake_hiergrasp.errors import HiergraspError
from drake_hiergrasp.experiments.common import (
    argv_or_sys,
    command,
    commit,
    feature_config,
    load_models,
    model_bytes,
    parser,
    perception_config,
    write,
)
from drake_hiergrasp.jobs import Runner, add_runner_options, runner_from_args
from drake_hiergrasp.real_frames import (
    DEV_SOURCES,
    GRASP_TYPES,
    HELD_OUT,
    by_frame,
    draw_frame_rows,
    evaluate_frame,
    real_targets,
    summarize,
)

DATA = Path("..") / "shared" / "real_tabletop"
"""The real table tops, relative to the working directory (a checkout's root)."""
MARKED = Path(__file__).resolve().parent / "real_frames_targets.json"
"""Hand-marked target boxes for the sources without masks (package data)."""


def marked_targets() -> dict:
    """The hand-marked boxes of ``MARKED``, by frame (``{"<source>/<frame>": ...}``)."""
    return json.loads(MARKED.read_text())["frames"]


def frames_worker(
    model_files: dict, backbone: str, targets: list, root: str, contact: bool = False
) -> dict:
    """``setup`` of a real-frame worker (once per process): the backbone, the models (their
    ``.npz`` bytes) and the targets by frame; the frames are read from ``root``;
    ``contact``: grasps slid onto the observed surface (``features.contact``)."""
    import torch

    from drake_hiergrasp.features.contact import ContactConfig
    from drake_hiergrasp.perception.backbones import make_backbone

    torch.set_num_threads(1)
    return {
        "net": make_backbone(backbone),
        "models": load_models(model_files),
        "targets": by_frame(targets),
        "root": Path(root),
        "contact": ContactConfig() if contact else None,
    }


def frame_job(state: dict, job: dict) -> dict:
    """``work`` of a real-frame worker: the benchmark's rows of one frame."""
    key = job["frame"]
    rows = evaluate_frame(
        key, state["targets"][key], state["models"], state["net"], state["root"], state["contact"]
    )
    return {"rows": rows}


def benchmark(targets, models, args, pictures, runner, signature=None) -> list[dict]:
    """``run_benchmark`` with one job per frame on ``runner`` (``drake_hiergrasp.jobs``);
    the pictures are drawn here, as each frame's rows arrive."""
    from drake_hiergrasp.jobs import Job, run_jobs

    keys = list(by_frame(targets))
    model_files = {t: model_bytes(m) for t, m in models.items()}
    out = run_jobs(
        [Job(k, {"frame": k}) for k in keys],
        frame_job,
        runner,
        setup=frames_worker,
        shared=(model_files, args.backbone, targets, str(args.data), args.contact == "on"),
        signature=signature,
        desc="real frames",
    )
    rows = []
    for k in keys:
        o = out[k]
        if not o.ok:
            raise HiergraspError(f"real frame {k} failed: {o.error.splitlines()[0]}")
        rows += o.result["rows"]
        if pictures is not None:
            draw_frame_rows(pictures, args.data, k, o.result["rows"])
    return rows


def _rate(rows, key="plausible") -> str:
    if not rows:
        return "-"
    k = sum(bool(r[key]) for r in rows)
    return f"{k}/{len(rows)} ({100 * k / len(rows):.0f} %)"


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Runs the real-frame benchmark with command-line arguments ``argv`` (default: the
    process's)."""
    argv = argv_or_sys(argv)
    p = parser(__doc__, prog)
    p.add_argument(
        "--data", type=Path, default=DATA, help=f"the real_tabletop folder (default: {DATA})"
    )
    p.add_argument("--models-dir", type=Path, default=None, help="cuboid.npz + cylinder.npz")
    p.add_argument("--stem", default="real_frames", help="results file name")
    p.add_argument("--no-pictures", action="store_true")
    p.add_argument(
        "--with-real-demos",
        action="store_true",
        help="also learn from the posed deepim_demo targets as real demonstrations "
        "('hiergrasp demos import'), leaving out each deepim_demo frame's own",
    )
    p.add_argument(
        "--contact",
        choices=("on", "off"),
        default="off",
        help="slide each grasp along its thumb-index line onto the object's observed "
        "surface (features.contact; default off, chosen on the development sources: "
        "the grasp as the features voted and the anchoring placed it)",
    )
    add_runner_options(p, workers=0)
    p.add_argument(
        "--sources",
        nargs="+",
        default=None,
        help="only these sources' frames (e.g. the development sources "
        f"{' '.join(DEV_SOURCES)}); default all",
    )
    args = p.parse_args(argv)
    import dataclasses
    import hashlib

    import torch

    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.learning import FeatureLearner
    from drake_hiergrasp.features.model_io import load_model
    from drake_hiergrasp.perception.backbones import make_backbone

    code = commit()  # the code this run imports, whatever is committed meanwhile
    runner: Runner = runner_from_args(args, args.out / f"{args.stem}.jsonl")
    torch.set_num_threads(2)
    net = make_backbone(args.backbone)
    t0 = time.perf_counter()
    targets = real_targets(args.data, marked_targets())
    if args.sources is not None:
        unknown = sorted(set(args.sources) - {t.source for t in targets})
        if unknown:
            p.error(f"no targets from source(s) {', '.join(unknown)} in {args.data}")
        targets = [t for t in targets if t.source in args.sources]
    rendered = {}
    if args.models_dir is None or args.with_real_demos:
        with GraspDataset.open(args.dataset) as ds:
            for t in GRASP_TYPES:
                rendered[t] = [ds[i] for i in ds.select(grasp_type=t, split="single")]

    def learn(extra=()):
        models = {}
        for t in GRASP_TYPES:
            records = rendered[t] + [r for r in extra if r.object_type == t]
            print(f"learning the {t} model from {len(records)} records ...", flush=True)
            learner = FeatureLearner(
                net,
                feature_config(args.locate_at, args.locate_by, args.parent_unit),
                perception_config(args.crop_size, args.scene_scale),
            )
            models[t] = learner.learn(records)
        return models

    pictures = None if args.no_pictures else args.out / args.stem
    real = []
    if args.with_real_demos:
        # Leave one frame out: the posed targets of the other deepim_demo frames join the
        # renders for each deepim_demo frame; all of them for the other sources.
        import tempfile

        from drake_hiergrasp.dataset.demos import import_demos
        from drake_hiergrasp.real_frames import write_pose_demos

        tmp = Path(tempfile.mkdtemp(prefix="real_demos_"))
        posed = [t for t in targets if t.source == "deepim_demo" and t.X_CO is not None]
        folders = write_pose_demos(posed, args.data, tmp)
        path, skipped = import_demos(folders, tmp / "real_demos.h5")
        print(f"{len(folders) - len(skipped)} real demonstrations ({len(skipped)} unreachable)")
        frame_of = {t.name: t.frame for t in posed}
        with GraspDataset.open(path) as ds:
            real = [ds[i] for i in range(len(ds))]
        rows = []
        for f in sorted(set(frame_of.values())):
            models = learn([r for r in real if frame_of[r.object_name] != f])
            fold = [t for t in targets if t.source == "deepim_demo" and t.frame == f]
            # Each fold has its own models: no results file to resume from.
            rows += benchmark(
                fold, models, args, pictures, dataclasses.replace(runner, results=None)
            )
        models = learn(real)
        others = [t for t in targets if t.source != "deepim_demo"]
        rows += benchmark(others, models, args, pictures, dataclasses.replace(runner, results=None))
        learn_s = eval_s = time.perf_counter() - t0
    else:
        if args.models_dir is not None:
            models = {
                t: load_model(args.models_dir / f"{t}.npz", backbone=net.name) for t in GRASP_TYPES
            }
        else:
            models = learn()
        learn_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        signature = {
            "data": str(args.data),
            "contact": args.contact,
            "models": {
                t: hashlib.sha256(model_bytes(m)).hexdigest()[:16] for t, m in models.items()
            },
        }
        rows = benchmark(targets, models, args, pictures, runner, signature)
        eval_s = time.perf_counter() - t1
    result = {"commit": code} | summarize(rows)
    result |= {"real_demonstrations": len(real), "learning_s": learn_s, "evaluation_s": eval_s}
    by_type = {t: [r for r in rows if r["object_type"] == t] for t in GRASP_TYPES}
    sources = sorted({r["source"] for r in rows})
    errs = [r["tip_error_cm"] for r in rows if r.get("tip_error_cm")]
    posed = [r for r in rows if r["source"] == "deepim_demo"]
    typed = [r for r in rows if r.get("chosen_type")]
    shifts = [r["resolution_shift_cm"] for r in rows if r.get("resolution_shift_cm") is not None]
    lines = [
        f"Real-frame benchmark (commit {result['commit']}): hier-feat models learned on our "
        "renders, each target given by its mask or box and grasped with the model of its type. "
        f"Development sources: {', '.join(DEV_SOURCES)}; held out: {', '.join(HELD_OUT)}.",
        "",
        "| source | held out | cuboids plausible | cylinders plausible |",
        "|---|---|---|---|",
    ]
    for s in sources:
        sel = {t: [r for r in by_type[t] if r["source"] == s] for t in GRASP_TYPES}
        lines.append(
            f"| {s} | {'yes' if s in HELD_OUT else 'no'} | {_rate(sel['cuboid'])} | "
            f"{_rate(sel['cylinder'])} |"
        )
    lines.append(
        f"| **all** | | **{_rate(by_type['cuboid'])}** | **{_rate(by_type['cylinder'])}** |"
    )
    ho = {t: [r for r in by_type[t] if r["held_out"]] for t in GRASP_TYPES}
    lines.append(f"| held out only | | {_rate(ho['cuboid'])} | {_rate(ho['cylinder'])} |")
    me = result["mean_tip_error_cm"]
    lines += [
        "",
        f"- Targets with an estimated pose (deepim_demo): {len(posed)}, with a grasp "
        f"{len(errs)}; mean tip error {'-' if me is None else f'{me:.2f} cm'} "
        "(the grasp rule on the posed box or cylinder).",
        f"- Grasps with a point below the table: {result['below_table']}; crashes: "
        f"{result['crashes']}.",
        "- Grasp type chosen by the conv-5 scores when both models are offered: "
        + (
            "-"
            if result["type_choice_correct"] is None
            else f"{100 * result['type_choice_correct']:.0f} % right ({len(typed)} targets)"
        )
        + ".",
        "- 1280x720 frames against the same frames at 640x360: largest grasp-point shift "
        + (
            "-"
            if not shifts
            else f"median {np.median(shifts):.2f} cm, max {np.max(shifts):.2f} cm ({len(shifts)})"
        )
        + ".",
        "",
        "| target | type | grasp | plausible | why not |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        why = (
            r.get("crashed")
            or r.get("reason")
            or "; ".join(r.get("plausibility", {}).get("reasons", []))
        )
        err = r.get("tip_error_cm")
        if err:
            why = (
                (why + "; " if why else "")
                + "tip errors "
                + ", ".join(f"{v:.1f}" for v in err.values())
                + " cm"
            )
        lines.append(
            f"| {r['key']} | {r['object_type']} | {'yes' if r['grasp'] else 'no'} | "
            f"{'yes' if r['plausible'] else 'no'} | {why} |"
        )
    write(args, args.stem, result, "\n".join(lines), command("real_frames", argv, prog))
    return 0


if __name__ == "__main__":
    main()
