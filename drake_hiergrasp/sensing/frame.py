"""An RGB-D frame: what every stage after the sensor consumes.

A frame (``RgbdFrame``) is the same whether it comes from the simulated Asus camera
(``sensing.rgbd``), a dataset record or a real camera (``sensing.files``): color (H, W, 3)
uint8 RGB, depth (H, W) float32 metres with NaN where the sensor has no return, the
intrinsics K (3 x 3) and the camera pose X_WC (optical frame C: z forward, x right, y down).
Needs numpy and ``pydrake.math`` only, so perception and learning do not load Drake's
systems framework.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform

from drake_hiergrasp.errors import FrameError, check_intrinsics, check_rigid


@dataclass
class RgbdFrame:
    """One RGB-D view."""

    color: np.ndarray
    """(H, W, 3) uint8, RGB."""
    depth: np.ndarray
    """(H, W) float32, metres along the optical axis; NaN where there is no return."""
    K: np.ndarray
    """(3, 3) intrinsics."""
    X_WC: RigidTransform
    """Pose of the camera's optical frame C in the world W."""
    label: np.ndarray | None = None
    """(H, W) int32 render labels (simulation only): the body index of what each pixel sees."""

    def __post_init__(self):
        validate_frame(self.color, self.depth, self.K, self.X_WC)


def validate_frame(
    color: np.ndarray, depth: np.ndarray, K: np.ndarray, X_WC: RigidTransform | None = None
) -> None:
    """Raises ``FrameError`` for wrong shapes or dtypes, mismatched sizes, bad intrinsics
    (see ``errors.check_intrinsics``) or a camera pose that is not rigid."""
    if not isinstance(color, np.ndarray) or color.ndim != 3 or color.shape[2] != 3:
        raise FrameError(
            f"color must be an (H, W, 3) RGB array, got shape {getattr(color, 'shape', None)}"
        )
    if color.dtype != np.uint8:
        raise FrameError(
            f"color must be uint8 (0..255), got {color.dtype}; convert with "
            "(img * 255).astype(np.uint8) if it is float in [0, 1]"
        )
    if not isinstance(depth, np.ndarray) or depth.ndim != 2:
        raise FrameError(
            f"depth must be an (H, W) array in metres, got shape {getattr(depth, 'shape', None)}"
        )
    if depth.dtype not in (np.float32, np.float64):
        raise FrameError(
            f"depth must be float metres, got {depth.dtype}; a uint16 depth "
            "image needs dividing by its depth scale (e.g. 1000 or 5000)"
        )
    if depth.shape != color.shape[:2]:
        raise FrameError(
            f"color {color.shape[:2]} and depth {depth.shape} differ in size; "
            "register the depth image to the color camera first"
        )
    check_intrinsics(K, depth.shape, "frame", FrameError)
    if X_WC is not None:
        if not isinstance(X_WC, RigidTransform):
            raise FrameError(f"X_WC must be a RigidTransform, got {type(X_WC).__name__}")
        check_rigid(X_WC.GetAsMatrix4(), "frame: camera pose X_WC", FrameError)


def point_cloud(
    depth: np.ndarray, K: np.ndarray, X_WC: RigidTransform | None = None, stride: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Back-projects valid depth pixels to 3D.

    Returns ``(points, pixels)``: (N, 3) float points in the camera frame C, or in the world
    W when ``X_WC`` is given, and the (N, 2) integer (row, col) of each point. Pixels with
    NaN, non-positive or infinite depth are skipped.
    """
    d = depth[::stride, ::stride]
    rows, cols = np.nonzero(np.isfinite(d) & (d > 0))
    z = d[rows, cols].astype(np.float64)
    rows, cols = rows * stride, cols * stride
    x = (cols - K[0, 2]) / K[0, 0] * z
    y = (rows - K[1, 2]) / K[1, 1] * z
    p_C = np.stack([x, y, z], axis=1)
    if X_WC is not None:
        p_C = X_WC.multiply(p_C.T).T
    return p_C, np.stack([rows, cols], axis=1)
