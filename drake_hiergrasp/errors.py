"""The project's error types, in one place, and the checks every loader shares.

Every problem a user can act on raises a ``HiergraspError`` (a ``ValueError``) whose
message names the file, the field and what to do; the ``hiergrasp`` command prints that one
line and exits 2. The older names stay importable from their modules (``FrameError`` from
``sensing.rgbd``, ``DatasetError`` from ``dataset.store`` ...): they are defined here.

The shared checks:

- ``check_rigid``: a 4x4 pose must be finite, its bottom row ``[0, 0, 0, 1]`` and its
  rotation orthonormal with determinant +1 within ``RIGID_TOL`` (max abs entry of
  ``R^T R - I``, and ``|det R - 1|``);
- ``check_name``: a name that becomes part of a file path holds only letters, digits,
  ``_ - .``, no separator and no ``..``;
- ``check_intrinsics``: fx, fy positive and finite, the principal point inside the image
  (within ``PRINCIPAL_POINT_MARGIN`` of its size).
"""

from __future__ import annotations

import math
import re

import numpy as np

RIGID_TOL = 1e-4
"""Tolerance of ``check_rigid`` (orthonormality and determinant of the rotation)."""
PRINCIPAL_POINT_MARGIN = 0.25
"""The principal point may lie this fraction of the image size outside the image."""


class HiergraspError(ValueError):
    """A user-facing problem; the message says what is wrong and what to do."""


class InputFileError(HiergraspError):
    """A file the project reads is missing, corrupt, truncated or holds invalid values."""


class FrameError(InputFileError):
    """An RGB-D frame (or one of its files) is unusable."""


class DatasetError(InputFileError):
    """A dataset file is unusable."""


class DemoError(DatasetError):
    """A demonstration folder (``dataset.demos``) is unusable; the message names the file
    and field."""


class ModelFileError(InputFileError):
    """A model file cannot be used."""


class SceneError(HiergraspError):
    """A scene, object or scenario description is wrong; the message names the field."""


class LearningError(HiergraspError):
    """Learning or prediction cannot proceed; the message says why."""


class NoGraspError(LearningError):
    """Prediction ran but found no grasp it can stand by (too few features fired, or the
    grasp points fail the geometric checks); the message says why."""


class BackboneError(HiergraspError):
    """A backbone or its weights cannot be used; the message says what to do."""


class WeightsError(InputFileError, BackboneError):
    """A weights file cannot be used (damaged, not numbers only, NaN, wrong shapes)."""


class UsageError(HiergraspError):
    """A command-line value is wrong (not a file problem)."""


_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")


def check_name(name, what: str = "name", error: type[HiergraspError] = SceneError) -> str:
    """``name`` if it is safe as one component of a file path, else ``error``."""
    if not isinstance(name, str) or not name:
        raise error(f"{what} must be a non-empty string, got {name!r}")
    if len(name) > 100 or ".." in name or not _NAME.match(name):
        raise error(
            f"{what} {name!r} is not allowed: use letters, digits, '_', '-' and '.' only "
            "(no path separators, no '..', at most 100 characters)"
        )
    return name


def check_rigid(X, where: str, error: type[HiergraspError] = InputFileError) -> np.ndarray:
    """``X`` as a (4, 4) float array when it is a rigid transform, else ``error``."""
    try:
        X = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{where}: a pose must be a 4x4 matrix of numbers") from None
    if X.shape != (4, 4):
        raise error(f"{where}: a pose must be 4x4, got shape {X.shape}")
    if not np.isfinite(X).all():
        raise error(f"{where}: the pose holds NaN or infinite values")
    if np.abs(X[3] - [0, 0, 0, 1]).max() > RIGID_TOL:
        raise error(f"{where}: the pose's bottom row is {X[3].tolist()}, not [0, 0, 0, 1]")
    R = X[:3, :3]
    with np.errstate(all="ignore"):  # huge entries: inf, reported as not rigid
        ortho = float(np.abs(R.T @ R - np.eye(3)).max())
        det = float(np.linalg.det(R))
    if not (ortho <= RIGID_TOL and abs(det - 1) <= RIGID_TOL):  # NaN from overflow fails
        raise error(
            f"{where}: the pose is not rigid (max |R^T R - I| = {ortho:.2g}, det R = "
            f"{det:.6g}; tolerance {RIGID_TOL:g}); give a rotation and a translation, "
            "no scale or shear"
        )
    return X


def is_finite_number(v) -> bool:
    """True for an int or float (not a bool) that is finite as a float (huge ints are not)."""
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def check_finite(a, where: str, error: type[HiergraspError] = InputFileError) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype.kind not in "fiu":
        raise error(f"{where}: expected numbers, got dtype {a.dtype}")
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise error(f"{where}: holds NaN or infinite values")
    return a


def check_intrinsics(
    K, image_size: tuple[int, int] | None, where: str, error: type[HiergraspError] = FrameError
) -> np.ndarray:
    """K (3x3 float) if usable for an image of ``image_size`` (H, W), else ``error``."""
    try:
        K = np.asarray(K, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{where}: intrinsics K must be a 3x3 matrix of numbers") from None
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise error(f"{where}: intrinsics K must be a finite 3x3 matrix, got shape {K.shape}")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if fx <= 0 or fy <= 0:
        raise error(f"{where}: the focal lengths fx={fx:g}, fy={fy:g} must be positive (pixels)")
    if np.abs(K[2] - [0, 0, 1]).max() > 1e-9 or K[1, 0] != 0:
        raise error(
            f"{where}: intrinsics K must have the form [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"
        )
    if image_size is not None:
        h, w = image_size
        m = PRINCIPAL_POINT_MARGIN
        if not (-m * w <= cx <= (1 + m) * w and -m * h <= cy <= (1 + m) * h):
            raise error(
                f"{where}: the principal point ({cx:g}, {cy:g}) lies far outside the {w}x{h} "
                f"image (allowed: within {m:.0%} of its size); check cx, cy (pixels, not "
                "normalised) and that the intrinsics belong to this image"
            )
    return K
