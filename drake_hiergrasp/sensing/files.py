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

Every problem raises ``FrameError`` saying what is wrong and what to do.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from drake_hiergrasp.sensing.rgbd import FrameError, RgbdFrame

PLAUSIBLE_DEPTH_M = (0.1, 10.0)
"""Median depths outside this range (m) are refused as a unit mistake."""


def _existing(path: str | Path, what: str) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FrameError(f"{what} file {path} does not exist")
    return path


def read_color(path: str | Path) -> np.ndarray:
    path = _existing(path, "color")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FrameError(f"cannot read color image {path}: not a PNG/JPEG image, or damaged")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_depth(path: str | Path, depth_scale: float | None = None) -> np.ndarray:
    """Depth in metres (float32, NaN = no return)."""
    path = _existing(path, "depth")
    if path.suffix == ".npy":
        try:
            d = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise FrameError(f"cannot read depth {path}: {e}") from None
        if d.ndim == 3 and d.shape[2] == 1:
            d = d[:, :, 0]
        if d.ndim != 2:
            raise FrameError(f"depth {path} has shape {d.shape}; expected (H, W) or (H, W, 1)")
        if not np.issubdtype(d.dtype, np.number):
            raise FrameError(f"depth {path} holds {d.dtype}, not numbers")
        d = d.astype(np.float32)
        if depth_scale:
            d = d / float(depth_scale)
    else:
        d = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH)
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


def read_intrinsics(path: str | Path) -> np.ndarray:
    """K from a JSON file (fx/fy/cx/cy, _fx/_fy/_cx/_cy, or K)."""
    path = _existing(path, "intrinsics")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise FrameError(f"intrinsics {path} is not JSON: {e}") from None
    if isinstance(data.get("K"), list):
        K = np.asarray(data["K"], float)
        if K.shape != (3, 3):
            raise FrameError(f"intrinsics {path}: K must be 3x3, got shape {K.shape}")
        return K
    values = []
    for key in ("fx", "fy", "cx", "cy"):
        v = data.get(key, data.get("_" + key))
        if v is None:
            raise FrameError(f"intrinsics {path} lacks '{key}' (give fx, fy, cx, cy or K)")
        values.append(float(v))
    return intrinsics(*values)


def intrinsics(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def read_pose(path: str | Path) -> RigidTransform:
    """X_WC from a JSON (``X_WC`` 4x4), ``.npy`` (4x4) or BerkeleyAutomation ``.tf`` file."""
    path = _existing(path, "camera pose")
    try:
        if path.suffix == ".tf":
            lines = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
            t = np.array(lines[2], float)
            R = np.array(lines[3:6], float)
        else:
            if path.suffix == ".npy":
                X = np.load(path, allow_pickle=False)
            else:
                X = np.asarray(json.loads(path.read_text())["X_WC"], float)
            X = np.asarray(X, float)
            if X.shape != (4, 4):
                raise FrameError(f"camera pose {path} must be 4x4, got shape {X.shape}")
            R, t = X[:3, :3], X[:3, 3]
    except FrameError:
        raise
    except (ValueError, IndexError, KeyError, OSError, json.JSONDecodeError) as e:
        raise FrameError(f"cannot read camera pose {path}: {e}") from None
    if R.shape != (3, 3) or abs(np.linalg.det(R) - 1) > 1e-3:
        raise FrameError(f"camera pose {path}: the rotation is not a rotation matrix")
    U, _, Vt = np.linalg.svd(R)  # clean up rounding in the file
    return RigidTransform(RotationMatrix(U @ Vt), t)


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
    K = read_intrinsics(intrinsics_path) if K is None else np.asarray(K, float)
    rgb = read_color(color)
    d = read_depth(depth, depth_scale)
    X_WC = read_pose(pose) if pose else RigidTransform()
    return RgbdFrame(rgb, d, K, X_WC)
