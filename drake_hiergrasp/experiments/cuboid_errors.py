"""Where the cuboid errors of Table I come from: the cross-validation errors along the box.

Reproduce:  .venv/bin/python experiments/cuboid_errors.py
       (or .venv/bin/hiergrasp evaluate cuboid-errors [options])
(needs data/r2_grasps.h5: '.venv/bin/hiergrasp dataset build')

The same leave-one-object-out folds as ``cross_validation.py``, for the cuboids, with each
predicted point's error split along the demonstrated grasp's own axes: along the box's front
face (toward its left edge, where the grasp rule puts the tips 3 cm from that edge), through
the box (front face to back face) and up. If the error is mostly along the face and follows
how much wider or narrower the held-out box is than the boxes it was learned from, the
features carry the box's centre and the offsets cannot know where its edge is. Writes
experiments/results/cuboid_errors.{json,md}.
"""

from __future__ import annotations

import numpy as np

from drake_hiergrasp.dataset.demonstration import grasp_targets
from drake_hiergrasp.experiments.common import argv_or_sys, command, evaluator, parser, write
from drake_hiergrasp.features.model import EFFECTORS
from drake_hiergrasp.features.prediction import predict
from drake_hiergrasp.scene.objects import load_object_set

FIELD = {"hand_frame": "p_CH", "thumb_tip": "p_CT", "index_tip": "p_CI"}
AXES = ("along the face", "through the box", "up")


def box_axes(record, spec) -> tuple[np.ndarray, float]:
    """(3, 3) rows: toward the left edge along the front face, front → back, up (world);
    and the front face's width (m)."""
    # The table height only moves the contact points up and down; the axes do not need it.
    g = grasp_targets(spec, record.X_WO, record.frame.X_WC, 0.0)
    left = g.approach_W / np.linalg.norm(g.approach_W)
    through = -g.n_WT
    R = record.X_WO.rotation().matrix()
    half = spec.half_extents()
    width = 2 * max(half[i] for i in range(3) if abs(R[:, i] @ left) > 0.7)
    return np.stack([left, through, np.cross(left, through)]), width


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Runs the cuboid-error split with command-line arguments ``argv``."""
    argv = argv_or_sys(argv)
    args = parser(__doc__, prog).parse_args(argv)
    ev = evaluator(args)
    specs = load_object_set("training")
    ds = ev.ds
    objects = ds.objects(split="single", grasp_type="cuboid")
    widths = {}
    for name in objects:
        rec = ev.record(ds.select(object_name=name, split="single")[0])
        widths[name] = box_axes(rec, specs[name])[1]
    per_object, rows = {}, []
    for name in objects:
        train_idx = ds.select(grasp_type="cuboid", split="single", exclude_object=name)
        model = ev.learner().learn([ev.record(i) for i in train_idx])
        train_width = np.mean([widths[o] for o in objects if o != name])
        signed = {e: [] for e in EFFECTORS}
        for i in ds.select(object_name=name, split="single"):
            r = ev.record(i)
            pred = predict(model, ev.backbone, tracer=ev.learner().tracer(r))
            axes, _ = box_axes(r, specs[name])
            R_WC = r.frame.X_WC.rotation().matrix()
            for e in EFFECTORS:
                err_W = R_WC @ (pred.points_C[e] - getattr(r, FIELD[e]))
                signed[e].append(axes @ err_W)
        entry = {"width_m": widths[name], "width_minus_training_mean_m": widths[name] - train_width}
        for e in EFFECTORS:
            s = np.array(signed[e])
            entry[e] = {
                "mean_signed_m": dict(zip(AXES, s.mean(0).tolist())),
                "rms_m": dict(zip(AXES, np.sqrt((s**2).mean(0)).tolist())),
            }
        per_object[name] = entry
        t = entry["thumb_tip"]
        rows.append(
            f"| {name} | {100 * widths[name]:.1f} | {100 * entry['width_minus_training_mean_m']:+.1f} | "
            + " | ".join(f"{100 * t['mean_signed_m'][a]:+.1f}" for a in AXES)
            + " | "
            + " | ".join(f"{100 * t['rms_m'][a]:.1f}" for a in AXES)
            + " |"
        )
        print(rows[-1], flush=True)
    dw = np.array([per_object[o]["width_minus_training_mean_m"] for o in objects])
    along = np.array([per_object[o]["thumb_tip"]["mean_signed_m"][AXES[0]] for o in objects])
    corr = float(np.corrcoef(dw, along)[0, 1])
    share = {
        e: {
            a: float(
                np.mean([per_object[o][e]["rms_m"][a] ** 2 for o in objects])
                / np.mean([sum(per_object[o][e]["rms_m"][b] ** 2 for b in AXES) for o in objects])
            )
            for a in AXES
        }
        for e in EFFECTORS
    }
    head = (
        "| held-out cuboid | face width (cm) | minus training mean (cm) | thumb mean error: "
        + " | ".join(AXES)
        + " (cm) | thumb rms: "
        + " | ".join(AXES)
        + " (cm) |\n|"
        + "---|" * 9
    )
    shares = "; ".join(
        f"{e}: " + ", ".join(f"{a} {100 * share[e][a]:.0f} %" for a in AXES) for e in EFFECTORS
    )
    md = "\n".join(
        [
            "Cuboid cross-validation errors split along each demonstrated grasp's box: along",
            "the front face (+: toward the left edge), through the box (+: front to back), up.",
            "",
            head,
            *rows,
            "",
            f"Share of the squared error along each axis: {shares}.",
            "",
            f"Correlation over the 6 folds between the held-out face width (minus the training "
            f"mean) and the thumb's mean error along the face: {corr:+.2f}.",
        ]
    )
    write(
        args,
        "cuboid_errors",
        {"per_object": per_object, "squared_error_share": share, "width_correlation": corr},
        md,
        command("cuboid_errors", argv, prog),
    )
    return 0


if __name__ == "__main__":
    main()
