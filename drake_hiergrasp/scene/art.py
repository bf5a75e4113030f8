"""Drawing primitives shared by object and table textures: procedural label faces, the
light wood, and the texture cache's file names.

``scene.textures`` (object meshes) and ``scene.appearance`` (varied faces, table tops) both
draw with these; neither needs the other's internals.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from drake_hiergrasp.paths import cache_dir


def label_face(rng, palette, text: str, w: int, h: int, kind: str) -> np.ndarray:
    """One face of a package (RGB uint8, h x w). kind: front, back, side, top."""
    bg, c1, c2 = palette[0], palette[1], palette[2]
    img = np.empty((h, w, 3), np.uint8)
    img[:] = bg
    font = cv2.FONT_HERSHEY_DUPLEX
    if kind == "top":
        cv2.circle(img, (w // 2, h // 2), int(0.35 * min(w, h)), c1, -1, cv2.LINE_AA)
        cv2.circle(img, (w // 2, h // 2), int(0.22 * min(w, h)), c2, 6, cv2.LINE_AA)
        return img
    if kind == "side":
        for _ in range(int(rng.integers(3, 6))):
            y0 = int(rng.uniform(0.05, 0.9) * h)
            cv2.rectangle(img, (0, y0), (w, y0 + int(rng.integers(6, 20))), c1, -1)
        for i in range(8):  # small print
            y = int(h * (0.15 + 0.09 * i))
            cv2.line(img, (int(0.1 * w), y), (int(rng.uniform(0.4, 0.9) * w), y), c2, 2)
        return img
    # front / back: a brand band with the name, a logo and (front) a barcode.
    band_y = int(rng.uniform(0.15, 0.35) * h)
    band_h = int(0.22 * h)
    cv2.rectangle(img, (0, band_y), (w, band_y + band_h), c1, -1)
    label = text.upper()[:10]
    scale = min(1.6, 0.9 * w / max(1, 22 * len(label)))
    size = cv2.getTextSize(label, font, scale, 2)[0]
    cv2.putText(
        img,
        label,
        ((w - size[0]) // 2, band_y + (band_h + size[1]) // 2),
        font,
        scale,
        c2 if kind == "front" else bg,
        2,
        cv2.LINE_AA,
    )
    cx, cy = int(rng.uniform(0.3, 0.7) * w), int(rng.uniform(0.62, 0.75) * h)
    r = int(rng.uniform(0.12, 0.18) * min(w, h))
    if kind == "front":
        cv2.circle(img, (cx, cy), r, c2, -1, cv2.LINE_AA)
        pts = np.array([[cx - r, cy + r], [cx, cy - r], [cx + r, cy + r]], np.int32)
        cv2.fillPoly(img, [pts], c1, cv2.LINE_AA)
        x = int(0.08 * w)
        while x < 0.4 * w:  # barcode
            bw = int(rng.integers(1, 5))
            cv2.rectangle(img, (x, int(0.88 * h)), (x + bw, int(0.97 * h)), (20, 20, 20), -1)
            x += bw + int(rng.integers(1, 4))
    else:
        for i in range(6):
            y = int(h * (0.6 + 0.06 * i))
            cv2.line(img, (int(0.1 * w), y), (int(0.9 * w), y), c1, 2)
    return img


def save_png(img_rgb: np.ndarray, path: Path) -> None:
    """Writes an RGB image as PNG."""
    if not cv2.imwrite(str(path), cv2.cvtColor(img_rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write texture {path}")


def cache_key(*parts) -> str:
    """A short hash of ``parts``: the name of a texture's cache folder."""
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:16]


def wood_texture(seed: int = 0) -> Path:
    """A light wood-grain PNG for the table top."""
    folder = cache_dir("objects", cache_key("wood", seed, 1))
    png = folder / "wood.png"
    if png.exists():
        return png
    rng = np.random.default_rng(seed)
    h, w = 512, 512
    y = np.arange(h)[:, None]
    x = np.arange(w)[None, :]
    grain = np.sin(0.09 * y + 3.0 * np.sin(0.011 * x + rng.uniform(0, 6)) + rng.uniform(0, 6))
    noise = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 3)
    t = 0.5 + 0.25 * grain + 0.15 * noise
    base = np.array([196, 160, 118], np.float32)
    img = np.clip(base[None, None, :] * (0.8 + 0.3 * t[..., None]), 0, 255).astype(np.uint8)
    save_png(img, png)
    return png
