"""Figures a reader would rather look at (the paper's Figs. 6-9 on our data), as PNG.

- ``feature_tree``: the learned hierarchical features, conv-5 → conv-4 → conv-3, with filter
  indices; the kept features of each end effector marked (Fig. 6).
- ``location_maps``: one feature's single-path gradient on the image at conv-5, conv-4 and
  conv-3 (Fig. 7).
- ``prediction_image``: grasp points (hand frame red, thumb tip green, index tip blue) and
  each feature's votes on the camera image (Figs. 8, 9).
- ``clutter_comparison``: hier-feat beside another method on the same cluttered frames.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from drake_hiergrasp.dataset.inspect import POINT_COLORS, draw_points, project  # noqa: E402
from drake_hiergrasp.features.model import GraspModel, GraspPrediction  # noqa: E402
from drake_hiergrasp.features.tracing import Tracer  # noqa: E402


def prediction_image(
    rgb: np.ndarray, K: np.ndarray, prediction: GraspPrediction, votes: bool = True
) -> np.ndarray:
    """The image with the grasp points and (small dots) the features' votes."""
    out = rgb.copy()
    if votes:
        for e, vs in prediction.votes.items():
            c = POINT_COLORS.get(e, (255, 255, 0))
            pale = tuple(int(0.5 * v + 0.5 * 255) for v in c)
            for v in vs:
                for uv in project(v.votes_C, K):
                    cv2.circle(out, (int(round(uv[0])), int(round(uv[1]))), 2, pale, -1)
                u, w = project(v.p_C, K)
                cv2.drawMarker(out, (int(round(u)), int(round(w))), c, cv2.MARKER_CROSS, 7, 1)
    return draw_points(out, K, prediction.points_C, radius=6)


def _crop_to_points(img: np.ndarray, K: np.ndarray, points: list[np.ndarray], pad=90):
    uv = np.array([project(p, K) for p in points])
    x0, y0 = np.maximum(uv.min(0) - pad, 0).astype(int)
    x1, y1 = np.minimum(uv.max(0) + pad, [img.shape[1], img.shape[0]]).astype(int)
    return img[y0:y1, x0:x1]


def save_prediction(path: Path, rgb, K, prediction: GraspPrediction, title: str = "") -> Path:
    img = prediction_image(rgb, K, prediction)
    fig, ax = plt.subplots(figsize=(8, 6))
    ax.imshow(img)
    ax.set_axis_off()
    handles = [
        plt.Line2D([], [], ls="", marker="o", color=np.array(c) / 255, label=e.replace("_", " "))
        for e, c in POINT_COLORS.items()
    ]
    ax.legend(handles=handles, loc="lower right", fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def feature_tree(model: GraspModel, path: Path) -> Path:
    """The tree of conv-5 → conv-4 → conv-3 filters; kept features in colour."""
    kept = {e: {tuple(f) for f in em.features} for e, em in model.effectors.items()}
    fig, ax = plt.subplots(figsize=(14, 6))
    leaves = [
        (f5, f4, f3)
        for f5 in model.conv5
        for f4 in model.tree.get(str(f5), [])
        for f3 in model.tree.get(f"{f5}/{f4}", [])
    ]
    if not leaves:
        raise ValueError(f"a {model.method} model has no feature tree to draw")
    xs3 = {leaf: i for i, leaf in enumerate(leaves)}
    xs4 = {}
    for f5 in model.conv5:
        for f4 in model.tree.get(str(f5), []):
            ch = [xs3[(f5, f4, f3)] for f3 in model.tree.get(f"{f5}/{f4}", [])]
            xs4[(f5, f4)] = float(np.mean(ch)) if ch else 0.0
    xs5 = {
        f5: float(np.mean([xs4[(f5, f4)] for f4 in model.tree.get(str(f5), [])]))
        for f5 in model.conv5
    }
    y5, y4, y3 = 2.0, 1.0, 0.0
    for (f5, f4), x4 in xs4.items():
        ax.plot([xs5[f5], x4], [y5, y4], color="0.7", lw=0.8, zorder=1)
        for f3 in model.tree.get(f"{f5}/{f4}", []):
            ax.plot([x4, xs3[(f5, f4, f3)]], [y4, y3], color="0.8", lw=0.6, zorder=1)
    roles = model.roles
    for f5, x in xs5.items():
        ax.scatter([x], [y5], s=260, c="0.3", zorder=2)
        ax.text(x, y5 + 0.12, str(f5), ha="center", fontsize=9)
    for (f5, f4), x in xs4.items():
        c = np.array(POINT_COLORS["hand_frame"]) / 255 if (f5, f4) in kept["hand_frame"] else "0.55"
        ax.scatter([x], [y4], s=120, c=[c] if not isinstance(c, str) else c, zorder=2)
        ax.text(x, y4 + 0.1, str(f4), ha="center", fontsize=7)
    for leaf, x in xs3.items():
        t, i = leaf in kept["thumb_tip"], leaf in kept["index_tip"]
        c = "0.75"
        if t and i:
            c = "orange"
        elif t:
            c = np.array(POINT_COLORS["thumb_tip"]) / 255
        elif i:
            c = np.array(POINT_COLORS["index_tip"]) / 255
        ax.scatter([x], [y3], s=40, c=[c] if not isinstance(c, str) else c, zorder=2)
        ax.text(x, y3 - 0.16, str(leaf[2]), ha="center", fontsize=5, rotation=90)
    ax.set_yticks(
        [y3, y4, y5], [f"conv-3 ({roles[0]})", f"conv-4 ({roles[1]})", f"conv-5 ({roles[2]})"]
    )
    ax.set_xticks([])
    ax.set_ylim(-0.45, 2.35)
    for s in ("top", "right", "bottom"):
        ax.spines[s].set_visible(False)
    ax.set_title(
        f"Hierarchical features of the {model.object_type} model ({model.method}, "
        f"{model.backbone}): red = hand frame, green = thumb, blue = index, orange = both tips",
        pad=14,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def location_maps(tracer: Tracer, feature: tuple[int, int, int], path: Path) -> Path:
    """The single-path gradient on the image of a feature at conv-5, conv-4 and conv-3."""
    p = tracer.p
    i3, i4, i5 = tracer.i3, tracer.i4, tracer.i5
    f5, f4, f3 = feature
    steps = [
        ("conv-5", i5, f5, tracer.conv5_max(f5)[0]),
        ("conv-4", i4, f4, tracer.conv4_max(f5, f4)[0]),
        ("conv-3", i3, f3, tracer.conv3_max(f5, f4, f3)[0]),
    ]
    crop = cv2.warpAffine(p.frame.color, p.A_crop, (p.x.shape[-1], p.x.shape[-2]))
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.8))
    axes[0].imshow(crop)
    axes[0].set_title("masked crop")
    for ax, (name, stage, f, unit) in zip(axes[1:], steps):
        if name == "conv-5":
            leaf, outs = tracer._forward_graph()
            import torch

            g4 = tracer._local_grad(i4, i5, f5, unit)
            (g,) = torch.autograd.grad(outs[i4][0], leaf, grad_outputs=g4, retain_graph=True)
            s = g[0].abs().sum(0).numpy()
        else:
            s = tracer.saliency(stage, f, unit)
        if s.shape != crop.shape[:2]:
            s = cv2.resize(s, crop.shape[1::-1], interpolation=cv2.INTER_LINEAR)
        ax.imshow(crop)
        s = np.clip(s / max(np.percentile(s, 99.5), 1e-12), 0, 1)
        ax.imshow(s, cmap="inferno", alpha=0.65)
        ax.set_title(f"{name} filter {f}")
    for ax in axes:
        ax.set_axis_off()
    fig.suptitle(f"Location maps of feature {feature}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def clutter_comparison(rows: list[tuple[np.ndarray, np.ndarray, dict]], path: Path) -> Path:
    """``rows`` of (rgb, K, {method: GraspPrediction or None}) side by side."""
    methods = list(rows[0][2])
    fig, axes = plt.subplots(len(rows), len(methods), figsize=(5 * len(methods), 3.6 * len(rows)))
    axes = np.atleast_2d(axes)
    for r, (rgb, K, preds) in enumerate(rows):
        for c, m in enumerate(methods):
            ax = axes[r, c]
            pred = preds[m]
            img = prediction_image(rgb, K, pred, votes=False) if pred is not None else rgb
            pts = list(pred.points_C.values()) if pred is not None else []
            ax.imshow(_crop_to_points(img, K, pts, pad=120) if pts else img)
            ax.set_axis_off()
            if r == 0:
                ax.set_title(m)
            if pred is None:
                ax.text(0.5, 0.5, "no grasp", transform=ax.transAxes, ha="center", color="w")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return Path(path)
