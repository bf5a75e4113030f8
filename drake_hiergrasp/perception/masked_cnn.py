"""The masked CNN perceiver: segment, crop around the object, masked forward pass.

The crop is a square around the object mask (with a margin) resized to the network's input
size, which normalises object scale; responses outside the (cropped) mask are zeroed in
every stage of the forward pass. ``Perception`` keeps what tracing needs: the input, the
mask, the role layers' activations and, per crop pixel, its 3D point in the camera frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
import torch

from drake_hiergrasp.errors import FrameError
from drake_hiergrasp.geometry import mask_bounds
from drake_hiergrasp.perception.backbones import Backbone
from drake_hiergrasp.perception.segmentation import (
    Segmentation,
    SegmentationConfig,
    segment_object,
)
from drake_hiergrasp.sensing.frame import RgbdFrame


@dataclass
class CropConfig:
    """How the network's input is cut from the frame."""

    size: int = 227
    """Side of the square network input (pixels)."""
    margin: float = 0.2
    """Margin around the mask's bounding box, as a fraction of its larger side."""
    quantum: int = 16
    """Crop centre and side on a grid of this many pixels (of an image 640 pixels wide;
    0: no grid), so that masks a pixel or two apart give the same network input."""
    min_side: int = 96
    """Smallest crop side in frame pixels of an image 640 pixels wide, scaled with the
    image's width (tiny objects are not blown up beyond this)."""
    scene_scale: float = 4.0
    """Where the mask holds several object regions (a whole table top), the input grows
    beyond ``size`` so that the largest region spans as many input pixels as it would
    alone, by at most this factor (1: the input is always ``size``): the network sees the
    objects of a scene at the scale it learned them at, one object per crop."""


@dataclass
class PerceptionConfig:
    """Segmentation and crop settings of the perceiver."""

    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    crop: CropConfig = field(default_factory=CropConfig)
    working_width: int = 640
    """Frames wider than this (pixels) are resampled to it before a scene is perceived
    (``working_frame``): the same scene at any resolution gives the same grasp, and the
    crop, at most a few hundred pixels of the frame, loses nothing it would keep."""


def working_frame(frame: RgbdFrame, width: int) -> tuple[RgbdFrame, float]:
    """``frame`` resampled to ``width`` pixels across (colour area-averaged, depth nearest,
    K scaled), and the scale factor; frames no wider are returned as they are."""
    h, w = frame.depth.shape
    if w <= width:
        return frame, 1.0
    size = (int(width), max(1, int(round(h * width / w))))
    sx, sy = size[0] / w, size[1] / h
    color = cv2.resize(frame.color, size, interpolation=cv2.INTER_AREA)
    depth = cv2.resize(frame.depth, size, interpolation=cv2.INTER_NEAREST)
    K = np.array(frame.K, float)
    K[0, 0], K[1, 1] = K[0, 0] * sx, K[1, 1] * sy
    K[0, 2], K[1, 2] = (K[0, 2] + 0.5) * sx - 0.5, (K[1, 2] + 0.5) * sy - 0.5
    return RgbdFrame(color, depth, K, frame.X_WC), sx


@dataclass
class Perception:
    """A frame after the masked forward pass."""

    frame: RgbdFrame
    segmentation: Segmentation
    A_crop: np.ndarray
    """(2, 3) affine map from frame pixels (u, v, 1) to crop pixels."""
    x: torch.Tensor
    """(1, 3, S, S) network input."""
    mask: torch.Tensor
    """(S, S) float object mask in crop pixels."""
    points_C: np.ndarray
    """(S, S, 3) camera-frame point seen by each crop pixel (NaN: no depth / off-frame)."""
    activations: dict[int, torch.Tensor]
    """Masked outputs of the role stages (conv-3, conv-4, conv-5), by stage index."""

    def crop_to_frame(self, uv: np.ndarray) -> np.ndarray:
        """Crop pixel coordinates (..., 2) → frame pixel coordinates."""
        A = np.vstack([self.A_crop, [0, 0, 1]])
        Ainv = np.linalg.inv(A)
        uv1 = np.concatenate([uv, np.ones((*uv.shape[:-1], 1))], -1)
        return (uv1 @ Ainv.T)[..., :2]


def _crop_side(bounds, width: int, config: CropConfig) -> tuple[float, float, float]:
    """The crop's side (frame pixels, before the grid) and centre (u, v) around a mask's
    ``bounds`` (``mask_bounds``) in a frame ``width`` pixels wide."""
    r0, r1, c0, c1 = bounds
    if r1 == 0:
        raise FrameError("the object mask is empty: nothing to crop around")
    r1, c1 = r1 - 1, c1 - 1  # the last row and column
    side = max(r1 - r0 + 1, c1 - c0 + 1)
    side = max(side * (1 + 2 * config.margin), config.min_side * width / 640)
    return side, (c0 + c1) / 2, (r0 + r1) / 2


def input_size(seg: Segmentation, config: CropConfig) -> int:
    """Side of the network input for ``seg`` (``CropConfig.scene_scale``): ``config.size``,
    or more where the mask holds several object regions, so that the largest region is
    as many input pixels across as its own crop would make it."""
    if config.scene_scale <= 1 or len(seg.objects) < 2:
        return config.size
    width = seg.mask.shape[1]
    whole, _, _ = _crop_side(mask_bounds(seg.mask), width, config)
    # The largest region's own mask: its pixels dilated by the segmentation's radius.
    r0, r1, c0, c1 = mask_bounds(seg.objects[0])
    r, h = seg.dilation, seg.mask.shape[0]
    dilated = (max(r0 - r, 0), min(r1 + r, h), max(c0 - r, 0), min(c1 + r, width))
    alone, _, _ = _crop_side(dilated, width, config)
    return int(round(config.size * float(np.clip(whole / alone, 1.0, config.scene_scale))))


def crop_transform(mask: np.ndarray, config: CropConfig, size: int | None = None) -> np.ndarray:
    """The (2, 3) affine map frame → crop for a square around the mask, ``size`` input
    pixels across (default ``config.size``)."""
    S = config.size if size is None else int(size)
    side, cu, cv = _crop_side(mask_bounds(mask), mask.shape[1], config)
    scale = mask.shape[1] / 640
    if config.quantum > 0:
        # On a grid, a mask that changes by a pixel or two gives the same crop.
        q = config.quantum * scale
        side = np.ceil(side / q) * q
        cu, cv = np.round(cu / q) * q, np.round(cv / q) * q
    s = S / side
    # Pixel centres: crop pixel j covers frame u = cu + (j + 0.5 - S/2) / s - 0.5.
    return np.array([[s, 0, S / 2 - 0.5 - s * cu], [0, s, S / 2 - 0.5 - s * cv]])


def perceive(
    frame: RgbdFrame,
    backbone: Backbone,
    config: PerceptionConfig | None = None,
    segmentation: Segmentation | None = None,
    forward=None,
) -> Perception:
    """Segments ``frame``, crops it around the object and runs the masked forward pass.

    ``forward(x, mask)``, if given, runs the forward pass instead and returns the role
    stages' outputs by stage index (for a caller that keeps more of the pass)."""
    config = config or PerceptionConfig()
    seg = segmentation or segment_object(frame, config.segmentation)
    S = input_size(seg, config.crop)
    A = crop_transform(seg.mask, config.crop, S)
    color = cv2.warpAffine(
        frame.color,
        A,
        (S, S),
        flags=cv2.INTER_AREA if A[0, 0] < 1 else cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(0, 0, 0),
    )
    mask = (
        cv2.warpAffine(
            seg.mask.astype(np.uint8),
            A,
            (S, S),
            flags=cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        > 0
    )
    K = frame.K
    h, w = frame.depth.shape
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    z = frame.depth.astype(np.float32)
    pts = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z], -1)
    points = cv2.warpAffine(
        pts,
        A,
        (S, S),
        flags=cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(np.nan,) * 3,
    )
    x = backbone.preprocess(color)
    m = torch.from_numpy(mask.astype(np.float32))
    if forward is not None:
        acts = forward(x, m)
    else:
        with torch.no_grad():
            acts = backbone.forward_stages(
                x, m, upto=backbone.role_indices[2], keep=backbone.role_indices
            )
    return Perception(
        frame=frame, segmentation=seg, A_crop=A, x=x, mask=m, points_C=points, activations=acts
    )
