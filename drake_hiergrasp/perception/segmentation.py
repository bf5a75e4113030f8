"""Table removal: RANSAC plane (open3d), points above it, a dilated 2D object mask.

Paper Section IV-A: "For each observed point cloud, we segment the flat supporting surface
using RANSAC and create a 2D mask that excludes pixels that are not part of the object in
the RGB image. This mask is dilated to preserve the boundary of the object."
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from drake_hiergrasp.sensing.rgbd import FrameError, RgbdFrame, point_cloud


@dataclass
class SegmentationConfig:
    """Parameters of the table removal (lengths in metres, sizes in pixels)."""

    stride: int = 2
    """Back-project every stride-th pixel for the plane fit (speed)."""
    plane_distance: float = 0.006
    """RANSAC inlier distance."""
    ransac_iterations: int = 300
    min_plane_fraction: float = 0.2
    """A plane must hold this fraction of the valid points, else there is no table."""
    min_height: float = 0.008
    """Points higher than this above the plane belong to objects."""
    max_height: float = 0.40
    """... and lower than this (ignores the robot, people, shelves)."""
    min_blob_pixels: int = 150
    """Connected regions smaller than this are noise."""
    ring_fraction: float = 0.6
    """A region stands on the table when this fraction of the valid pixels around it are
    table (plane inliers)."""
    drop_border_regions: bool = True
    """Regions cut by the image border are not taken as objects (grippers, shelves, the
    edge of the scene)."""
    keep: str = "all"
    """'all' object regions (clutter stays in the mask, as in the paper) or the 'largest'."""
    dilation: int = 5
    """Mask dilation radius (pixels)."""
    seed: int = 0
    """RANSAC seed (results are deterministic)."""


@dataclass
class Segmentation:
    """The table plane and the object mask of one frame."""

    mask: np.ndarray
    """(H, W) bool, dilated object mask."""
    raw_mask: np.ndarray
    """(H, W) bool, the pixels above the table before dilation."""
    plane_C: np.ndarray
    """(4,) plane a x + b y + c z + d = 0 in the camera frame, normal (a, b, c) toward the
    camera (i.e. up out of the table), unit length."""
    height: np.ndarray
    """(H, W) height above the plane (m); NaN where depth is missing."""

    @property
    def up_C(self) -> np.ndarray:
        return self.plane_C[:3]


def fit_table_plane(frame: RgbdFrame, config: SegmentationConfig) -> np.ndarray:
    """RANSAC plane of the dominant surface, oriented toward the camera."""
    depth = frame.depth
    valid = np.isfinite(depth) & (depth > 0)
    if not valid.any():
        raise FrameError(
            "depth has no valid pixel (all NaN, zero or infinite); check the "
            "depth image and its units"
        )
    p_C, _ = point_cloud(depth, frame.K, stride=config.stride)
    if len(p_C) < 100:
        raise FrameError(f"depth has only {len(p_C)} valid points; too few to find a table")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p_C))
    o3d.utility.random.seed(config.seed)
    plane, inliers = cloud.segment_plane(config.plane_distance, 3, config.ransac_iterations)
    if len(inliers) < config.min_plane_fraction * len(p_C):
        raise FrameError(
            f"no table plane: the best plane holds {len(inliers)} of {len(p_C)} points "
            f"(< {config.min_plane_fraction:.0%}); the view must show the supporting surface"
        )
    plane = np.asarray(plane, float)
    plane /= np.linalg.norm(plane[:3])
    if plane[3] < 0:  # the camera (origin) must be on the positive side
        plane = -plane
    return plane


def segment_object(frame: RgbdFrame, config: SegmentationConfig | None = None) -> Segmentation:
    """The dilated mask of everything standing on the table."""
    config = config or SegmentationConfig()
    plane = fit_table_plane(frame, config)
    h, w = frame.depth.shape
    K = frame.K
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    z = frame.depth.astype(np.float64)
    p = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z], -1)
    height = p @ plane[:3] + plane[3]
    above = (height > config.min_height) & (height < config.max_height)
    above &= np.isfinite(height)
    inliers = np.abs(height) < config.plane_distance
    raw = _clean(above, inliers, np.isfinite(height), config)
    if not raw.any():
        raise FrameError(
            "no object above the table: nothing stands more than "
            f"{1000 * config.min_height:.0f} mm above the fitted plane"
        )
    r = config.dilation
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    mask = cv2.dilate(raw.astype(np.uint8), kernel) > 0
    return Segmentation(mask=mask, raw_mask=raw, plane_C=plane, height=height)


def _clean(
    above: np.ndarray, inliers: np.ndarray, valid: np.ndarray, config: SegmentationConfig
) -> np.ndarray:
    """Connected regions above the plane that stand on it: large enough, inside the image
    and ringed by table (plane inliers make up most of the valid pixels around them)."""
    m = cv2.morphologyEx(above.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    h, w = above.shape
    ring_kernel = np.ones((15, 15), np.uint8)
    keep = []
    for i, a in enumerate(areas):
        if a < config.min_blob_pixels:
            continue
        x, y, bw, bh = stats[i + 1, :4]
        x0, y0, x1, y1 = max(x - 8, 0), max(y - 8, 0), min(x + bw + 8, w), min(y + bh + 8, h)
        blob = labels[y0:y1, x0:x1] == i + 1
        ring = (cv2.dilate(blob.astype(np.uint8), ring_kernel) > 0) & ~blob
        ring &= valid[y0:y1, x0:x1] & ~above[y0:y1, x0:x1]
        if ring.sum() == 0:
            continue
        fraction = float(inliers[y0:y1, x0:x1][ring].mean())
        at_border = x == 0 or y == 0 or x + bw == w or y + bh == h
        if at_border and config.drop_border_regions:
            continue
        if fraction >= config.ring_fraction:
            keep.append(i + 1)
    if config.keep == "largest" and keep:
        keep = [max(keep, key=lambda k: areas[k - 1])]
    return np.isin(labels, keep)
