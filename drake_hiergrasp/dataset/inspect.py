"""Looking at a dataset: counts per split and object, contact sheets with the grasp points."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.visualization import write_png

# The paper's figures: red hand frame, green thumb tip, blue index tip (RGB).
POINT_COLORS = {"hand_frame": (230, 30, 30), "thumb_tip": (30, 200, 30), "index_tip": (40, 90, 255)}


def project(p_C: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel (u, v) of camera-frame points (..., 3)."""
    p = np.asarray(p_C, float)
    return np.stack(
        [K[0, 0] * p[..., 0] / p[..., 2] + K[0, 2], K[1, 1] * p[..., 1] / p[..., 2] + K[1, 2]],
        axis=-1,
    )


def draw_points(
    rgb: np.ndarray, K: np.ndarray, points_C: dict[str, np.ndarray], radius: int = 6
) -> np.ndarray:
    """A copy of ``rgb`` with hand/thumb/index points (camera frame) drawn as discs."""
    out = rgb.copy()
    for name, p in points_C.items():
        u, v = project(p, K)
        color = POINT_COLORS.get(name, (255, 255, 0))
        cv2.circle(
            out, (int(round(u)), int(round(v))), radius + 2, (255, 255, 255), -1, cv2.LINE_AA
        )
        cv2.circle(out, (int(round(u)), int(round(v))), radius, color, -1, cv2.LINE_AA)
    return out


def contact_sheet(
    ds: GraspDataset,
    indices: list[int],
    path: Path,
    cols: int = 6,
    tile: tuple[int, int] = (320, 240),
) -> Path:
    """A grid of the records' images, target outlined, demonstrated points drawn."""
    if not indices:
        raise ValueError("no records to draw")
    rows = (len(indices) + cols - 1) // cols
    w, h = tile
    sheet = np.full((rows * (h + 18), cols * w, 3), 255, np.uint8)
    for k, i in enumerate(indices):
        r = ds[i]
        img = r.frame.color.copy()
        contours, _ = cv2.findContours(
            r.object_mask().astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        cv2.drawContours(img, contours, -1, (255, 255, 0), 2)
        img = draw_points(img, r.frame.K, r.targets_C, radius=7)
        img = cv2.resize(img, tile, interpolation=cv2.INTER_AREA)
        y0, x0 = (k // cols) * (h + 18), (k % cols) * w
        sheet[y0 : y0 + h, x0 : x0 + w] = img
        cv2.putText(
            sheet,
            r.record_id,
            (x0 + 4, y0 + h + 13),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.42,
            (0, 0, 0),
            1,
            cv2.LINE_AA,
        )
    return write_png(path, sheet)


def counts_table(ds: GraspDataset) -> str:
    """Markdown table of records per split and object."""
    counts = ds.counts()
    lines = ["| split | object | type | records |", "|---|---|---|---|"]
    types = dict(zip(ds.meta("object_name"), ds.meta("object_type")))
    for split, per_object in counts.items():
        for name, n in per_object.items():
            lines.append(f"| {split} | {name} | {types[name]} | {n} |")
        lines.append(f"| **{split}** | | | **{sum(per_object.values())}** |")
    return "\n".join(lines)


def inspect(path: Path, out_dir: Path) -> dict:
    """Counts, and one contact sheet per split (``contact_sheet_<split>.png``)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with GraspDataset.open(path) as ds:
        files = {}
        for split in ("single", "clutter", "novel"):
            idx = ds.select(split=split)
            if idx:
                files[split] = contact_sheet(
                    ds, idx, out_dir / f"contact_sheet_{split}.png", cols=10 if len(idx) > 60 else 6
                )
        table = counts_table(ds)
        (out_dir / "counts.md").write_text(table + "\n")
        attempts = np.array(ds.f["demo_attempts"][()])
        summary = {
            "records": len(ds),
            "table": table,
            "files": files,
            "size_mb": Path(path).stat().st_size / 1e6,
            "full_ik_solves_per_record": float(attempts.mean()),
            "min_distance_mm": float(1000 * np.min(ds.f["demo_min_distance"][()])),
        }
    return summary
