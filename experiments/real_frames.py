"""The real-frame benchmark: hier-feat grasp points on real RGB-D table tops (issue 12).

Reproduce:  .venv/bin/python experiments/real_frames.py
(needs data/r2_grasps.h5, '.venv/bin/hiergrasp dataset build', and ../shared/real_tabletop)

One hier-feat model per grasp type is learned from all 60 single-object rendered records
of that type (or read from --models-dir). Every cuboid and cylinder standing on a table in
the 22 real frames is a target (objects in masks and labels; hand-marked boxes in
experiments/real_frames_targets.json where a source has no masks). Each target is grasped
with the model of its type (the target given as its mask or box), judged by the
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
import subprocess
import sys
import time
import traceback
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _common import parser, write  # noqa: E402

from drake_hiergrasp.real_frames import (  # noqa: E402
    GRASP_TYPES,
    evaluate_target,
    read_real_frame,
    real_targets,
)

HERE = Path(__file__).resolve().parent
DATA = HERE.parents[1] / "shared" / "real_tabletop"
MARKED = HERE / "real_frames_targets.json"
DEV_SOURCES = ("graspnet6dof_demo", "m2t2_real")
HELD_OUT = ("deepim_demo", "uoc_demo", "osd_uoais")


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=HERE
        ).stdout.strip()
    except OSError:
        return "unknown"


def _rate(rows, key="plausible") -> str:
    if not rows:
        return "-"
    k = sum(bool(r[key]) for r in rows)
    return f"{k}/{len(rows)} ({100 * k / len(rows):.0f} %)"


def _picture(path: Path, frame, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    K = frame.K
    fig, ax = plt.subplots(figsize=(8, 8 * frame.color.shape[0] / frame.color.shape[1]))
    ax.imshow(frame.color)
    ax.set_axis_off()
    colors = {"hand_frame": "yellow", "thumb_tip": "red", "index_tip": "cyan"}
    for r in rows:
        if not r["grasp"]:
            continue
        uv = {}
        for k, p in r["points_C"].items():
            p = np.asarray(p)
            uv[k] = (K[0, 0] * p[0] / p[2] + K[0, 2], K[1, 1] * p[1] / p[2] + K[1, 2])
            ax.plot(*uv[k], "o", color=colors[k], ms=6, mec="k")
        ax.plot(
            [uv["thumb_tip"][0], uv["index_tip"][0]],
            [uv["thumb_tip"][1], uv["index_tip"][1]],
            "-",
            color="lime" if r["plausible"] else "magenta",
            lw=2,
        )
    ax.set_title(
        f"{path.stem}: thumb red, index cyan, hand yellow; green = plausible", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main() -> None:
    p = parser(__doc__)
    p.add_argument("--data", type=Path, default=DATA, help="the real_tabletop folder")
    p.add_argument("--models-dir", type=Path, default=None, help="cuboid.npz + cylinder.npz")
    p.add_argument("--stem", default="real_frames", help="results file name")
    p.add_argument("--no-pictures", action="store_true")
    args = p.parse_args()
    import torch

    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.learning import FeatureConfig, FeatureLearner
    from drake_hiergrasp.features.model_io import load_model
    from drake_hiergrasp.perception.backbones import make_backbone

    torch.set_num_threads(2)
    net = make_backbone(args.backbone)
    t0 = time.perf_counter()
    models = {}
    for t in GRASP_TYPES:
        if args.models_dir is not None:
            models[t] = load_model(args.models_dir / f"{t}.npz", backbone=net.name)
            continue
        with GraspDataset.open(args.dataset) as ds:
            records = [ds[i] for i in ds.select(grasp_type=t, split="single")]
        print(f"learning the {t} model from {len(records)} records ...", flush=True)
        models[t] = FeatureLearner(net, FeatureConfig(locate_at=args.locate_at)).learn(records)
    learn_s = time.perf_counter() - t0
    marked = json.loads(MARKED.read_text())["frames"] if MARKED.is_file() else {}
    targets = real_targets(args.data, marked)
    by_frame: dict[str, list] = {}
    for t in targets:
        by_frame.setdefault(f"{t.source}/{t.frame}", []).append(t)
    rows = []
    t1 = time.perf_counter()
    pictures = args.out / args.stem
    for key, ts in tqdm(by_frame.items(), desc="real frames", unit="frame"):
        frame = read_real_frame(args.data / key)
        frame_rows = []
        for t in ts:
            try:
                r = evaluate_target(
                    t, frame, models, net, resolution_check=frame.depth.shape[1] >= 1280
                ).__dict__
            except Exception as e:  # a crash is a result to report, not to hide
                r = {"key": t.key, "source": t.source, "object_type": t.object_type}
                r |= {"grasp": False, "plausible": False, "reason": "", "below_table": False}
                r["crashed"] = f"{type(e).__name__}: {e}"
                traceback.print_exc()
            r["held_out"] = t.source in HELD_OUT
            frame_rows.append(r)
        rows.extend(frame_rows)
        if not args.no_pictures:
            pictures.mkdir(parents=True, exist_ok=True)
            _picture(pictures / f"{key.replace('/', '_')}.png", frame, frame_rows)
    eval_s = time.perf_counter() - t1

    def rate(sel):
        return float(np.mean([r["plausible"] for r in sel])) if sel else float("nan")

    by_type = {t: [r for r in rows if r["object_type"] == t] for t in GRASP_TYPES}
    sources = sorted({r["source"] for r in rows})
    errs = [r["tip_error_cm"] for r in rows if r.get("tip_error_cm")]
    posed = [r for r in rows if r["source"] == "deepim_demo"]
    typed = [r for r in rows if r.get("chosen_type")]
    shifts = [r["resolution_shift_cm"] for r in rows if r.get("resolution_shift_cm") is not None]
    result = {
        "commit": _commit(),
        "plausible": {t: rate(by_type[t]) for t in GRASP_TYPES},
        "plausible_held_out": {
            t: rate([r for r in by_type[t] if r["held_out"]]) for t in GRASP_TYPES
        },
        "per_source": {
            s: {
                t: {
                    "targets": len([r for r in by_type[t] if r["source"] == s]),
                    "plausible": rate([r for r in by_type[t] if r["source"] == s]),
                    "grasps": sum(r["grasp"] for r in by_type[t] if r["source"] == s),
                }
                for t in GRASP_TYPES
            }
            for s in sources
        },
        "mean_tip_error_cm": float(np.mean([np.mean(list(e.values())) for e in errs]))
        if errs
        else None,
        "posed_targets": len(posed),
        "posed_with_grasp": len(errs),
        "below_table": sum(bool(r.get("below_table")) for r in rows),
        "crashes": sum(bool(r.get("crashed")) for r in rows),
        "type_choice_correct": float(np.mean([r["chosen_type"] == r["object_type"] for r in typed]))
        if typed
        else None,
        "resolution_shift_cm": {
            "median": float(np.median(shifts)) if shifts else None,
            "max": float(np.max(shifts)) if shifts else None,
            "n": len(shifts),
        },
        "dev_sources": list(DEV_SOURCES),
        "held_out_sources": list(HELD_OUT),
        "learning_s": learn_s,
        "evaluation_s": eval_s,
        "targets": rows,
    }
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
    lines.append(f"| **all** | | **{_rate(by_type['cuboid'])}** | **{_rate(by_type['cylinder'])}** |")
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
        why = r.get("crashed") or r.get("reason") or "; ".join(
            r.get("plausibility", {}).get("reasons", [])
        )
        err = r.get("tip_error_cm")
        if err:
            why = (why + "; " if why else "") + "tip errors " + ", ".join(
                f"{v:.1f}" for v in err.values()
            ) + " cm"
        lines.append(
            f"| {r['key']} | {r['object_type']} | {'yes' if r['grasp'] else 'no'} | "
            f"{'yes' if r['plausible'] else 'no'} | {why} |"
        )
    cmd = "python experiments/real_frames.py " + " ".join(sys.argv[1:])
    write(args, args.stem, result, "\n".join(lines), cmd.strip())


if __name__ == "__main__":
    main()
