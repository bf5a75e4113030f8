"""Procedural packaging textures and textured OBJ meshes for the scene's objects.

The CNN must see structure, not flat colour (with one texture repeated on every face, the
most stable features sit on the top label). So each object gets its own
deterministic "product label": a brand band with its name, a logo, small print and a barcode
on the front; different art on the back and sides; a plain lid. Cuboids are OBJ boxes whose
faces map to different cells of one texture atlas; cylinders wrap a label round the side.

Everything is generated from (name, seed) and cached under ``cache_dir("objects")``.
``style="labels"`` (the default) is that original look, every lid the same disc and ring;
``style="varied"`` fills each face from ``scene.appearance.varied_face`` instead:
photographs and label kinds mixed, no shared lid pattern.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from drake_hiergrasp.errors import SceneError, check_name
from drake_hiergrasp.paths import cache_dir
from drake_hiergrasp.scene.appearance import varied_face
from drake_hiergrasp.scene.art import cache_key, label_face, save_png
from drake_hiergrasp.scene.art import wood_texture as wood_texture  # callers import it here

CELL = 256  # pixels per atlas cell
# Atlas layout (3 columns x 2 rows of CELL x CELL):
#   row 0: +x (back), -x (front), +y (left side)
#   row 1: -y (right side), +z (top), -z (bottom)
_BOX_CELLS = {"+x": (0, 0), "-x": (1, 0), "+y": (2, 0), "-y": (0, 1), "+z": (1, 1), "-z": (2, 1)}
STYLES = ("varied", "labels")


def _face_maker(style: str):
    """The function drawing one face for ``style``: (rng, palette, text, w, h, kind) -> RGB."""
    if style not in STYLES:
        raise SceneError(f"texture style '{style}' is unknown; use one of {STYLES}")
    if style == "labels":
        return label_face
    return varied_face


def _style_key(style: str) -> tuple:
    # The labels style keeps its original cache key, so existing caches stay valid.
    return () if style == "labels" else (style,)


def _rng(name: str, seed: int) -> np.random.Generator:
    digest = hashlib.sha256(f"{name}:{seed}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def _palette(rng: np.random.Generator, colors: list[list[float]] | None) -> list[tuple]:
    if colors:
        base = [tuple(int(255 * c) for c in rgb[:3]) for rgb in colors]
    else:
        hsv = np.uint8([[[rng.integers(0, 180), rng.integers(120, 255), rng.integers(90, 230)]]])
        base = [tuple(int(v) for v in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])]
    while len(base) < 3:
        hsv = np.uint8([[[rng.integers(0, 180), rng.integers(60, 255), rng.integers(60, 255)]]])
        base.append(tuple(int(v) for v in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0]))
    return base


def _write_obj(path: Path, png: Path, vertices, uvs, normals, faces) -> None:
    """faces: lists of (vertex, uv, normal) 0-based index triples."""
    mtl = path.with_suffix(".mtl")
    mtl.write_text(f"newmtl label\nKa 1 1 1\nKd 1 1 1\nKs 0.1 0.1 0.1\nNs 10\nmap_Kd {png.name}\n")
    lines = [f"mtllib {mtl.name}", "usemtl label"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in uvs]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in normals]
    lines += ["f " + " ".join(f"{v + 1}/{t + 1}/{n + 1}" for v, t, n in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")


def _cache_file(folder: Path, name: str, suffix: str) -> Path:
    """``folder/<name><suffix>``, refusing a name that would leave the cache folder."""
    check_name(name, "object name (it names the texture cache's files)", SceneError)
    path = folder / f"{name}{suffix}"
    if path.resolve().parent != folder.resolve():
        raise SceneError(f"object name {name!r} would write outside the texture cache")
    return path


def textured_box_obj(
    name: str,
    seed: int,
    size: tuple[float, float, float],
    colors: list[list[float]] | None = None,
    text: str = "",
    style: str = "labels",
) -> Path:
    """A box of ``size`` (x, y, z metres, centred) as an OBJ with a per-face atlas texture.

    -x is the front face (brand label and barcode; it faces the robot at yaw 0), +x the
    back, +-y the sides, +z the lid. ``style``: see the module docstring.
    """
    make_face = _face_maker(style)
    key = cache_key("box", name, seed, tuple(size), colors, text, 3, *_style_key(style))
    folder = cache_dir("objects", key)
    obj = _cache_file(folder, name, ".obj")
    if obj.exists():
        return obj
    rng = _rng(name, seed)
    palette = _palette(rng, colors)
    atlas = np.zeros((2 * CELL, 3 * CELL, 3), np.uint8)
    kinds = {"-x": "front", "+x": "back", "+y": "side", "-y": "side", "+z": "top", "-z": "top"}
    for face, (col, row) in _BOX_CELLS.items():
        atlas[row * CELL : (row + 1) * CELL, col * CELL : (col + 1) * CELL] = make_face(
            rng, palette, text or name, CELL, CELL, kinds[face]
        )
    png = _cache_file(folder, name, ".png")
    save_png(atlas, png)

    hx, hy, hz = (s / 2 for s in size)
    # For each face: outward axis, the (u, v) axes along the face as seen from outside.
    faces_def = {
        "+x": ((hx, 0, 0), (0, 1, 0), (0, 0, 1)),
        "-x": ((-hx, 0, 0), (0, -1, 0), (0, 0, 1)),
        "+y": ((0, hy, 0), (-1, 0, 0), (0, 0, 1)),
        "-y": ((0, -hy, 0), (1, 0, 0), (0, 0, 1)),
        "+z": ((0, 0, hz), (0, 1, 0), (-1, 0, 0)),
        "-z": ((0, 0, -hz), (0, 1, 0), (1, 0, 0)),
    }
    half = np.array([hx, hy, hz])
    vertices, uvs, normals, faces = [], [], [], []
    for face, (c, u_ax, v_ax) in faces_def.items():
        col, row = _BOX_CELLS[face]
        c, u_ax, v_ax = np.array(c), np.array(u_ax), np.array(v_ax)
        hu, hv = abs(u_ax) @ half, abs(v_ax) @ half
        base = len(vertices)
        for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            vertices.append(c + su * hu * u_ax + sv * hv * v_ax)
            # Image rows go down, texture v goes up: row 0 is the top of the atlas.
            uvs.append(((col + (su + 1) / 2) / 3, 1 - (row + 1 - (sv + 1) / 2) / 2))
        normals.append(c / np.linalg.norm(c))
        faces.append([(base + i, base + i, len(normals) - 1) for i in range(4)])
    _write_obj(obj, png, vertices, uvs, normals, faces)
    return obj


def textured_cylinder_obj(
    name: str,
    seed: int,
    radius: float,
    height: float,
    colors: list[list[float]] | None = None,
    text: str = "",
    segments: int = 48,
    style: str = "labels",
) -> Path:
    """A cylinder (axis +z, centred) as an OBJ: a label wrapped round the side, art on the
    caps. ``style``: see the module docstring."""
    make_face = _face_maker(style)
    key = cache_key("cyl", name, seed, radius, height, colors, text, 3, *_style_key(style))
    folder = cache_dir("objects", key)
    obj = _cache_file(folder, name, ".obj")
    if obj.exists():
        return obj
    rng = _rng(name, seed)
    palette = _palette(rng, colors)
    circumference_px = 4 * CELL
    side_h = 2 * CELL
    # The label: front art on half of the circumference, back art on the other half.
    side = np.concatenate(
        [
            make_face(rng, palette, text or name, circumference_px // 2, side_h, "front"),
            make_face(rng, palette, text or name, circumference_px // 2, side_h, "back"),
        ],
        axis=1,
    )
    cap = make_face(rng, palette, "", CELL, CELL, "top")
    cap_col = np.concatenate([cap, np.zeros_like(cap)], axis=0)  # 2 CELL tall
    atlas = np.concatenate([side, cap_col], axis=1)  # (2 CELL) x (5 CELL)
    png = _cache_file(folder, name, ".png")
    save_png(atlas, png)
    w_total = circumference_px + CELL
    u_side = circumference_px / w_total

    vertices, uvs, normals, faces = [], [], [], []
    hz = height / 2
    # Side: the seam (u = 0) at +y, so the front art (first half of u) is centred on -x,
    # toward the robot.
    for i in range(segments + 1):
        a = np.pi / 2 + 2 * np.pi * i / segments
        x, y = radius * np.cos(a), radius * np.sin(a)
        vertices += [(x, y, -hz), (x, y, hz)]
        uvs += [(u_side * i / segments, 0.0), (u_side * i / segments, 1.0)]
        normals += [(np.cos(a), np.sin(a), 0.0)] * 2
    for i in range(segments):
        b = 2 * i
        faces.append([(k, k, k) for k in (b, b + 2, b + 3, b + 1)])
    for z, sign in ((hz, 1), (-hz, -1)):  # caps, mapped to the top cell
        normals.append((0.0, 0.0, float(sign)))
        n = len(normals) - 1
        center = len(vertices)
        vertices.append((0, 0, z))
        uvs.append((u_side + 0.5 * (1 - u_side), 0.75))
        ring = []
        for i in range(segments):
            a = 2 * np.pi * i / segments
            vertices.append((radius * np.cos(a), radius * np.sin(a), z))
            uvs.append((u_side + (0.5 + 0.5 * np.cos(a)) * (1 - u_side), 0.75 + 0.25 * np.sin(a)))
            ring.append(len(vertices) - 1)
        for i in range(segments):
            a, b = ring[i], ring[(i + 1) % segments]
            tri = (
                [(center, center, n), (a, a, n), (b, b, n)]
                if sign > 0
                else [(center, center, n), (b, b, n), (a, a, n)]
            )
            faces.append(tri)
    _write_obj(obj, png, vertices, uvs, normals, faces)
    return obj
