"""Varied surface images: photographs on object faces, and table-top textures.

A texture shortcut made features learned on renders fail on real frames: every object's lid
carried the same disc, and the features learned the disc. Here each face of an object gets its own
content, drawn from (name, seed): a crop of a photograph, recoloured, often overprinted with a
procedural label element, or a procedural label of a kind that need not match the face. The
photographs are the ones scikit-image ships inside its package (``skimage.data``; nothing is
downloaded). Table tops come in wood, photo and plain kinds with per-seed colours.
"""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np

from drake_hiergrasp.errors import SceneError
from drake_hiergrasp.paths import cache_dir
from drake_hiergrasp.scene.art import cache_key, label_face, save_png, wood_texture

# Images bundled in scikit-image's package folder (skimage/data/*.png|jpg): loading them
# needs no network. Colour and grey photographs for object faces; grey textures for tables.
FACE_PHOTOS = (
    "astronaut",
    "chelsea",
    "coffee",
    "rocket",
    "hubble_deep_field",
    "retina",
    "immunohistochemistry",
    "colorwheel",
    "camera",
    "coins",
    "moon",
    "page",
    "text",
    "clock",
    "cell",
)
TABLE_PHOTOS = ("gravel", "grass", "brick", "moon", "page")
TABLE_KINDS = ("wood", "photo", "plain")


@functools.cache
def photo(name: str) -> np.ndarray:
    """A scikit-image bundled photograph as (H, W, 3) uint8 RGB (grey ones repeated)."""
    import skimage.data

    img = np.asarray(getattr(skimage.data, name)())
    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    img = img[:, :, :3]
    if img.dtype != np.uint8:
        img = np.clip(img * (255.0 if img.max() <= 1 else 1.0), 0, 255).astype(np.uint8)
    img.setflags(write=False)
    return img


def _is_grey(img: np.ndarray) -> bool:
    return bool(np.all(img[:, :, 0] == img[:, :, 1]) and np.all(img[:, :, 1] == img[:, :, 2]))


def _crop(rng: np.random.Generator, img: np.ndarray, w: int, h: int, scale=(0.3, 1.0)):
    """A random crop of ``img`` with the aspect of (w, h), resized to it, maybe flipped."""
    ih, iw = img.shape[:2]
    aspect = w / h
    ch = min(ih, iw / aspect) * rng.uniform(*scale)
    cw = ch * aspect
    y0 = int(rng.uniform(0, ih - ch))
    x0 = int(rng.uniform(0, iw - cw))
    out = img[y0 : y0 + max(2, int(ch)), x0 : x0 + max(2, int(cw))]
    out = cv2.resize(np.ascontiguousarray(out), (w, h), interpolation=cv2.INTER_AREA)
    if rng.uniform() < 0.5:
        out = out[:, ::-1]
    return np.ascontiguousarray(out)


def recolour(rng: np.random.Generator, img: np.ndarray, palette: list[tuple]) -> np.ndarray:
    """Grey images through a two-colour ramp from the palette (or left grey); colour images
    hue-rotated and re-saturated."""
    if _is_grey(img):
        if rng.uniform() < 0.25:
            return img
        dark = np.array(palette[int(rng.integers(1, 3))], np.float32) * rng.uniform(0.1, 0.5)
        light = np.array(palette[0], np.float32) * 0.4 + 255 * 0.6 * rng.uniform(0.5, 1.0)
        t = img[:, :, :1].astype(np.float32) / 255.0
        return np.clip(dark + t * (light - dark), 0, 255).astype(np.uint8)
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV).astype(np.float32)
    hsv[:, :, 0] = (hsv[:, :, 0] + rng.uniform(0, 180)) % 180
    hsv[:, :, 1] = np.clip(hsv[:, :, 1] * rng.uniform(0.6, 1.4), 0, 255)
    hsv[:, :, 2] = np.clip(hsv[:, :, 2] * rng.uniform(0.7, 1.15), 0, 255)
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)


def _overprint(rng, img: np.ndarray, palette, text: str) -> np.ndarray:
    """A procedural label element over a photo: a brand band, a frame, small print or none."""
    h, w = img.shape[:2]
    img = img.copy()
    choice = rng.uniform()
    c1, c2 = palette[1], palette[2]
    if choice < 0.4 and text:
        y0 = int(rng.uniform(0.05, 0.7) * h)
        bh = int(rng.uniform(0.12, 0.25) * h)
        cv2.rectangle(img, (0, y0), (w, y0 + bh), c1, -1)
        label = text.upper()[:10]
        scale = min(1.6, 0.9 * w / max(1, 22 * len(label)))
        size = cv2.getTextSize(label, cv2.FONT_HERSHEY_DUPLEX, scale, 2)[0]
        org = ((w - size[0]) // 2, y0 + (bh + size[1]) // 2)
        cv2.putText(img, label, org, cv2.FONT_HERSHEY_DUPLEX, scale, c2, 2, cv2.LINE_AA)
    elif choice < 0.6:
        t = int(rng.uniform(0.03, 0.1) * min(w, h))
        cv2.rectangle(img, (t // 2, t // 2), (w - t // 2, h - t // 2), c1, t)
    elif choice < 0.8:
        x0 = int(rng.uniform(0.05, 0.5) * w)
        for i in range(int(rng.integers(3, 8))):
            y = int(h * (0.55 + 0.06 * i))
            if y < h:
                cv2.line(img, (x0, y), (int(min(w - 1, x0 + rng.uniform(0.2, 0.5) * w)), y), c2, 2)
    return img


def varied_face(
    rng: np.random.Generator, palette: list[tuple], text: str, w: int, h: int, kind: str
) -> np.ndarray:
    """One face (RGB uint8, h x w) of a package with varied content. kind: front, back,
    side or top (where the face is); the content may be a photo or any label kind."""
    if rng.uniform() < 0.5:
        name = FACE_PHOTOS[int(rng.integers(len(FACE_PHOTOS)))]
        img = recolour(rng, _crop(rng, photo(name), w, h), palette)
        return _overprint(rng, img, palette, text if kind != "side" else "")
    # Procedural, but not tied to the face: a lid may carry a brand band or stripes.
    kinds = {"front": ("front", "back"), "back": ("back", "side", "front")}
    label_kind = str(rng.choice(kinds.get(kind, ("front", "back", "side"))))
    return label_face(rng, palette, text if label_kind != "side" else "", w, h, label_kind)


def _wood(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    y = np.arange(h)[:, None]
    x = np.arange(w)[None, :]
    f = rng.uniform(0.04, 0.2)
    warp = rng.uniform(1.0, 5.0)
    grain = np.sin(f * y + warp * np.sin(rng.uniform(0.005, 0.02) * x + rng.uniform(0, 6)))
    noise = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 3)
    t = 0.5 + 0.25 * grain + 0.15 * noise
    hsv = np.uint8([[[rng.integers(5, 25), rng.integers(60, 200), rng.integers(60, 210)]]])
    base = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32)
    img = base[None, None, :] * (0.8 + 0.3 * t[..., None])
    if rng.uniform() < 0.5:  # planks: sometimes the table top is made of boards
        n = int(rng.integers(3, 8))
        for k in range(1, n):
            r = int(k * h / n)
            img[max(0, r - 1) : r + 1] *= 0.6
    return np.clip(img, 0, 255).astype(np.uint8)


def table_texture(kind: str = "wood", seed: int = 0, tiles: int = 1) -> Path:
    """A table-top texture PNG: ``wood`` (grain in varied browns, sometimes boards),
    ``photo`` (a recoloured bundled texture photograph: gravel, grass, brick...), ``plain``
    (one colour with faint mottling). ``wood`` with seed 0 is the original light wood.
    ``tiles`` > 1: the texture repeated tiles x tiles times in a 1024 px image (for large
    surfaces such as floors and walls)."""
    if kind not in TABLE_KINDS:
        raise SceneError(f"table texture '{kind}' is unknown; use one of {TABLE_KINDS}")
    if tiles > 1:
        png = cache_dir("objects", cache_key("table", kind, seed, 1, tiles)) / f"table_{kind}.png"
        if not png.exists():
            one = cv2.imread(str(table_texture(kind, seed)), cv2.IMREAD_COLOR)[:, :, ::-1]
            side = 1024 // tiles
            one = cv2.resize(one, (side, side), interpolation=cv2.INTER_AREA)
            save_png(np.ascontiguousarray(np.tile(one, (tiles, tiles, 1))), png)
        return png
    if kind == "wood" and seed == 0:
        return wood_texture(0)
    png = cache_dir("objects", cache_key("table", kind, seed, 1)) / f"table_{kind}.png"
    if png.exists():
        return png
    rng = np.random.default_rng([seed, TABLE_KINDS.index(kind)])
    h = w = 512
    if kind == "wood":
        img = _wood(rng, h, w)
    elif kind == "photo":
        name = TABLE_PHOTOS[int(rng.integers(len(TABLE_PHOTOS)))]
        src = _crop(rng, photo(name), w, h, scale=(0.4, 1.0))
        tiles = int(rng.integers(1, 3))
        if tiles > 1:  # a finer pattern: the crop repeated
            small = cv2.resize(src, (w // tiles, h // tiles), interpolation=cv2.INTER_AREA)
            src = np.tile(small, (tiles, tiles, 1))
        grey = src[:, :, :1].astype(np.float32) / 255.0
        contrast = rng.uniform(0.2, 0.7)
        hsv = np.uint8([[[rng.integers(0, 180), rng.integers(0, 150), rng.integers(70, 200)]]])
        base = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32)
        img = np.clip(base * (1 - contrast / 2 + contrast * grey), 0, 255).astype(np.uint8)
    else:
        hsv = np.uint8([[[rng.integers(0, 180), rng.integers(0, 120), rng.integers(30, 200)]]])
        base = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32)
        mottle = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 8)
        mottle /= max(float(mottle.std()), 1e-6)
        img = np.clip(base * (1 + 0.04 * mottle[..., None]), 0, 255).astype(np.uint8)
    save_png(img, png)
    return png


__all__ = ["FACE_PHOTOS", "TABLE_KINDS", "photo", "recolour", "table_texture", "varied_face"]
