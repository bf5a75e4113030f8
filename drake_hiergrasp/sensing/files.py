"""Reading an RGB-D frame from files: a real camera's color, depth, intrinsics and pose.

- color: PNG or JPEG (any 8-bit image OpenCV reads), RGB order in the frame;
- depth: ``.npy`` in metres, (H, W) or (H, W, 1); or a 16-bit PNG with a depth scale (units
  per metre: 1000 for millimetres, 5000 for the TUM RGB-D benchmark); 0, NaN or inf mean no
  return;
- intrinsics: a JSON file with ``fx, fy, cx, cy`` (also the ``_fx``... keys of
  BerkeleyAutomation's ``.intr`` files, or ``K`` as a 3x3 list), or the four numbers given
  directly;
- camera pose X_WC (optional, default identity: the world is the camera frame): a JSON
  file with ``X_WC`` (4x4), a ``.npy`` 4x4, or a BerkeleyAutomation ``.tf`` file.

Every problem raises ``FrameError`` naming the file and field, saying what is wrong and
what to do: damaged files, wrong JSON types, non-finite numbers, a non-positive focal
length, a principal point far outside the image, a pose that is not rigid.
"""

from __future__ import annotations

import json
import tokenize
import zipfile
import zlib
from pathlib import Path

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from drake_hiergrasp.errors import FrameError, check_intrinsics, check_rigid, is_finite_number
from drake_hiergrasp.sensing.frame import RgbdFrame

PLAUSIBLE_DEPTH_M = (0.1, 10.0)
"""Median depths outside this range (m) are refused as a unit mistake."""


NPY_ERRORS = (
    ValueError,
    OSError,
    EOFError,
    SyntaxError,
    tokenize.TokenError,
    MemoryError,
    OverflowError,
    UnicodeDecodeError,
    zipfile.BadZipFile,
    zlib.error,
    NotImplementedError,
)
"""What ``np.load(..., allow_pickle=False)`` raises on a damaged ``.npy`` (its header is
parsed as Python literal text)."""


def _existing(path: str | Path, what: str) -> Path:
    path = Path(path)
    if path.is_dir():
        raise FrameError(f"{what} file {path} is a folder; give the file itself")
    if not path.is_file():
        raise FrameError(f"{what} file {path} does not exist")
    return path


def _load_npy(path: Path, what: str) -> np.ndarray:
    """An array from a ``.npy`` file (no pickle), or ``FrameError`` naming the file."""
    try:
        a = np.load(path, allow_pickle=False)
    except NPY_ERRORS as e:
        text = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise FrameError(f"cannot read {what} {path}: not a valid .npy file ({text})") from None
    if not isinstance(a, np.ndarray):
        raise FrameError(f"{what} {path} holds several arrays (.npz); give one .npy array")
    return a


def read_color(path: str | Path) -> np.ndarray:
    path = _existing(path, "color")
    try:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    except cv2.error:
        bgr = None
    if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.size == 0:
        raise FrameError(f"cannot read color image {path}: not a PNG/JPEG image, or damaged")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_depth(path: str | Path, depth_scale: float | None = None) -> np.ndarray:
    """Depth in metres (float32, NaN = no return)."""
    path = _existing(path, "depth")
    if depth_scale is not None and not (is_finite_number(depth_scale) and depth_scale > 0):
        raise FrameError(f"depth scale {depth_scale} must be a positive number (units per metre)")
    if path.suffix == ".npy":
        d = _load_npy(path, "depth")
        if d.ndim == 3 and d.shape[2] == 1:
            d = d[:, :, 0]
        if d.ndim != 2 or d.size == 0:
            raise FrameError(f"depth {path} has shape {d.shape}; expected (H, W) or (H, W, 1)")
        if d.dtype.kind not in "fiu":
            raise FrameError(f"depth {path} holds {d.dtype}, not real numbers")
        d = d.astype(np.float32)
        if depth_scale:
            d = d / float(depth_scale)
    else:
        try:
            d = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH)
        except cv2.error:
            d = None
        if d is None:
            raise FrameError(f"cannot read depth image {path}: not a 16-bit PNG, or damaged")
        if d.ndim != 2:
            raise FrameError(f"depth image {path} has {d.shape[2]} channels; expected one")
        if d.dtype != np.uint16:
            raise FrameError(f"depth image {path} is {d.dtype}; a depth PNG must be 16-bit")
        if not depth_scale:
            raise FrameError(
                f"{path} is a 16-bit depth image: give its depth scale (units per metre), "
                "e.g. --depth-scale 1000 for millimetres or 5000 for TUM RGB-D"
            )
        d = d.astype(np.float32) / float(depth_scale)
    with np.errstate(invalid="ignore"):
        d[~np.isfinite(d) | (d <= 0)] = np.nan
    valid = np.isfinite(d)
    if not valid.any():
        raise FrameError(f"depth {path} has no valid pixel (all zero or NaN)")
    med = float(np.median(d[valid]))
    lo, hi = PLAUSIBLE_DEPTH_M
    if med > hi:
        raise FrameError(
            f"depth {path}: median {med:.1f} is implausible in metres; it looks like "
            f"millimetres (or another unit): pass --depth-scale 1000 (or the right scale)"
        )
    if med < lo:
        raise FrameError(
            f"depth {path}: median {med:.4f} m is implausibly small; check --depth-scale"
        )
    return d


def _json(path: Path, what: str):
    try:
        return json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise FrameError(f"{what} {path} is not JSON: {e}") from None
    except OSError as e:
        raise FrameError(f"cannot read {what} {path}: {e.strerror or e}") from None
    except RecursionError:
        raise FrameError(f"{what} {path} is nested too deeply to be a {what} file") from None


def _number(v, where: str) -> float:
    if not is_finite_number(v):
        raise FrameError(f"{where} must be a finite number, got {v!r}")
    return float(v)


def read_intrinsics(path: str | Path) -> np.ndarray:
    """K from a JSON file (fx/fy/cx/cy, _fx/_fy/_cx/_cy, or K); fx, fy must be positive.
    The principal point is checked against the image in ``load_frame``."""
    path = _existing(path, "intrinsics")
    data = _json(path, "intrinsics")
    if not isinstance(data, dict):
        raise FrameError(
            f"intrinsics {path} must be a JSON object with fx, fy, cx, cy (or K), "
            f"got a {type(data).__name__}"
        )
    if "K" in data and isinstance(data["K"], list):
        rows = data["K"]
        if len(rows) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in rows):
            raise FrameError(f"intrinsics {path}: field 'K' must be a 3x3 list of numbers")
        K = np.array(
            [[_number(v, f"intrinsics {path}: field 'K'") for v in r] for r in rows], float
        )
        return check_intrinsics(K, None, f"intrinsics {path}: field 'K'")
    values = []
    for key in ("fx", "fy", "cx", "cy"):
        v = data.get(key, data.get("_" + key))
        if v is None:
            raise FrameError(f"intrinsics {path} lacks '{key}' (give fx, fy, cx, cy or K)")
        values.append(_number(v, f"intrinsics {path}: field '{key}'"))
    return check_intrinsics(intrinsics(*values), None, f"intrinsics {path}")


def intrinsics(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def read_pose(path: str | Path) -> RigidTransform:
    """X_WC from a JSON (``X_WC`` 4x4), ``.npy`` (4x4) or BerkeleyAutomation ``.tf`` file
    (two frame names, the translation, the 3 rows of the rotation). The pose must be rigid
    within ``errors.RIGID_TOL`` (see ``check_rigid``); rounding below that is cleaned up."""
    path = _existing(path, "camera pose")
    where = f"camera pose {path}"
    if path.suffix == ".tf":
        try:
            text = path.read_text()
        except (OSError, UnicodeDecodeError) as e:
            raise FrameError(f"cannot read {where}: {e}") from None
        lines = [ln.split() for ln in text.splitlines() if ln.strip()]
        if len(lines) != 6 or [len(ln) for ln in lines[2:]] != [3, 3, 3, 3]:
            raise FrameError(
                f"{where}: a .tf file has 6 lines: two frame names, the translation "
                "(3 numbers) and the rotation's 3 rows (3 numbers each)"
            )
        try:
            t = np.array(lines[2], float)
            R = np.array(lines[3:6], float)
        except ValueError as e:
            raise FrameError(f"{where}: {e}") from None
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = R, t
    elif path.suffix == ".npy":
        X = _load_npy(path, "camera pose")
        if X.dtype.kind not in "fiu":
            raise FrameError(f"{where} holds {X.dtype}, not real numbers")
    else:
        data = _json(path, "camera pose")
        if not isinstance(data, dict) or "X_WC" not in data:
            raise FrameError(f"{where} must be a JSON object with the field 'X_WC' (4x4)")
        X = data["X_WC"]
        if not (
            isinstance(X, list)
            and len(X) == 4
            and all(isinstance(r, list) and len(r) == 4 for r in X)
            and all(isinstance(v, int | float) and not isinstance(v, bool) for r in X for v in r)
        ):
            raise FrameError(f"{where}: field 'X_WC' must be a 4x4 list of numbers")
    X = check_rigid(X, where, FrameError)
    U, _, Vt = np.linalg.svd(X[:3, :3])  # clean up rounding in the file
    return RigidTransform(RotationMatrix(U @ Vt), X[:3, 3])


def load_frame(
    color: str | Path,
    depth: str | Path,
    K: np.ndarray | None = None,
    intrinsics_path: str | Path | None = None,
    depth_scale: float | None = None,
    pose: str | Path | None = None,
) -> RgbdFrame:
    """An ``RgbdFrame`` from files (see the module docstring)."""
    if K is None and intrinsics_path is None:
        raise FrameError("no camera intrinsics: give an intrinsics JSON file or fx, fy, cx and cy")
    where = f"intrinsics {intrinsics_path}" if K is None else "intrinsics (--fx --fy --cx --cy)"
    K = read_intrinsics(intrinsics_path) if K is None else check_intrinsics(K, None, where)
    rgb = read_color(color)
    d = read_depth(depth, depth_scale)
    check_intrinsics(K, d.shape, f"{where} for depth {depth}")
    X_WC = read_pose(pose) if pose else RigidTransform()
    return RgbdFrame(rgb, d, K, X_WC)
