"""Table removal: RANSAC planes (open3d), the support plane, points above it, object masks.

Paper Section IV-A: "For each observed point cloud, we segment the flat supporting surface
using RANSAC and create a 2D mask that excludes pixels that are not part of the object in
the RGB image. This mask is dilated to preserve the boundary of the object."

Real scenes need more than the largest plane: in clutter and in wide views the largest
plane can be the floor or a wall. Several candidate planes are extracted (the largest, then
the largest of what is left, ...); the support plane is the candidate with the most object
pixels standing on it (regions above it and ringed by it), or, when a target is given, the
one the target stands on. With a camera pose, only near-horizontal planes are candidates.
Pixel sizes are given for a 640-pixel-wide image and scale with the image, and the inlier
distance grows with a depth sensor's noise at the table's distance, so one configuration
fits cameras from 0.3 to 1.5 m at any resolution.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass, field

import cv2
import numpy as np
import open3d as o3d

from drake_hiergrasp.errors import FrameError
from drake_hiergrasp.sensing.frame import RgbdFrame, point_cloud


@dataclass
class SegmentationConfig:
    """Parameters of the table removal (lengths in metres; pixel sizes for an image 640
    pixels wide, scaled with the image's width)."""

    stride: int = 2
    """Back-project every stride-th pixel for the plane fit (speed)."""
    plane_distance: float = 0.006
    """RANSAC inlier distance; at least ``noise_sigmas`` times the sensor noise at the
    plane's distance (``depth_noise_sigma``)."""
    ransac_iterations: int = 300
    ransac_points: int = 3000
    """RANSAC searches for each plane among at most this many of the points (an even
    subsample); the plane's inliers are then counted on all of them and the plane refitted
    (``refits``), which settles it where the full search's settles (within 0.1 mm on the
    rendered and real frames of ``tests/test_fast_paths.py``). 0: search the full (strided)
    cloud. Measured on the development frames (``benchmarks/bench_plane_fit.py``): 3,000
    points keep the support plane of 6,000 within 0.03 mm on the real ones and 0.3 mm on
    the renders (one of 18 finds the floor too), at 20-35 % less CPU."""
    min_plane_fraction: float = 0.05
    """A candidate plane must hold this fraction of the valid points."""
    max_planes: int = 4
    """At most this many candidate planes are extracted."""
    max_tilt_deg: float = 30.0
    """With a camera pose (``X_WC`` not the identity), candidate planes' normals are
    within this angle of the world's +z."""
    view_tilt_deg: tuple[float, float] = (15.0, 100.0)
    """Without a camera pose, a table is seen from above: its normal, in the camera frame,
    is that of a plane viewed at a downward tilt in this range (deg below the horizon) ..."""
    max_roll_deg: float = 35.0
    """... with the camera rolled by at most this much (walls and the faces of big boxes
    fail this test)."""
    min_height: float = 0.008
    """Points higher than this above the plane belong to objects (at least
    ``noise_sigmas`` times the sensor noise at their distance)."""
    max_height: float = 0.50
    """... and lower than this (ignores the robot, people, shelves)."""
    noise_sigmas: float = 3.0
    """Inlier distance and minimum height in units of the depth noise's standard deviation
    (``depth_noise_sigma``)."""
    min_blob_pixels: int = 150
    """Connected regions smaller than this are noise."""
    ring_fraction: float = 0.5
    """A region stands on the table when this fraction of the valid pixels around it are
    table (plane inliers)."""
    drop_border_regions: bool = False
    """Drop regions cut by the image border (by default they are kept: an object cut by
    the border is cropped, not lost)."""
    keep: str = "all"
    """'all' object regions (clutter stays in the mask, as in the paper) or the 'largest'."""
    dilation: int = 5
    """Mask dilation radius (pixels)."""
    seed: int = 0
    """RANSAC seed. RANSAC runs on one thread (open3d's multi-threaded RANSAC returns
    another plane from run to run on some frames)."""
    refits: int = 10
    """After RANSAC, the plane is refitted by least squares to the inliers of the last fit
    this many times (its inliers counted on all points): it settles on the plane of the
    surface, the same whichever of its many near-equal hypotheses RANSAC returned (at
    another resolution, on a subsample, with another seed). 1: one refit to RANSAC's own
    inliers."""
    reference_width: int = 640
    """Image width (pixels) the pixel sizes above are given for."""


def depth_noise_sigma(z: np.ndarray | float) -> np.ndarray | float:
    """Standard deviation (m) of a structured-light depth sensor's axial noise at depth z
    (m), the Kinect/Primesense model of Nguyen, Izadi & Lovell (3DIMPVT 2012)."""
    return 0.0012 + 0.0019 * (np.asarray(z) - 0.4) ** 2


@dataclass
class Target:
    """Which object to grasp: a pixel, a box or a mask (frame pixels; exactly one)."""

    at: tuple[float, float] | None = None
    """(u, v) pixel on the object."""
    roi: tuple[int, int, int, int] | None = None
    """(u0, v0, u1, v1) box around the object (u1, v1 exclusive)."""
    mask: np.ndarray | None = None
    """(H, W) bool mask of the object."""

    def __post_init__(self):
        given = [x is not None for x in (self.at, self.roi, self.mask)]
        if sum(given) != 1:
            raise FrameError("a target is exactly one of a pixel, a box or a mask")

    def scaled(self, s: float, shape: tuple[int, int]) -> Target:
        """The same target in a frame resampled by ``s`` to ``shape`` (H, W)."""
        if s == 1.0:
            return self
        if self.mask is not None:
            m = cv2.resize(self.mask.astype(np.uint8), shape[::-1], interpolation=cv2.INTER_NEAREST)
            return Target(mask=m > 0)
        if self.roi is not None:
            return Target(roi=tuple(float(x) * s for x in self.roi))
        return Target(at=tuple((float(x) + 0.5) * s - 0.5 for x in self.at))

    def region(self, shape: tuple[int, int]) -> np.ndarray:
        """(H, W) bool: the pixels the target names (a pixel: that pixel)."""
        h, w = shape
        out = np.zeros((h, w), bool)
        if self.mask is not None:
            if self.mask.shape != (h, w):
                raise FrameError(
                    f"the target mask is {self.mask.shape[1]}x{self.mask.shape[0]}, the frame "
                    f"{w}x{h}; give a mask of the frame's size"
                )
            return self.mask.astype(bool)
        if self.roi is not None:
            u0, v0, u1, v1 = (int(round(float(x))) for x in self.roi)
            if not (u1 > u0 and v1 > v0):
                raise FrameError(
                    f"target box {self.roi} is empty: give u0,v0,u1,v1 with u1>u0, v1>v0"
                )
            u0, u1 = max(u0, 0), min(u1, w)
            v0, v1 = max(v0, 0), min(v1, h)
            if u1 <= u0 or v1 <= v0:
                raise FrameError(f"target box {self.roi} lies outside the {w}x{h} image")
            out[v0:v1, u0:u1] = True
            return out
        u, v = self.at
        if not (np.isfinite(u) and np.isfinite(v) and 0 <= u < w and 0 <= v < h):
            raise FrameError(f"target pixel ({u}, {v}) lies outside the {w}x{h} image")
        out[int(v), int(u)] = True
        return out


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
    objects: list[np.ndarray] = field(default_factory=list)
    """(H, W) bool raw masks of the separate object regions on the table, largest first
    (one entry, the target, when a target was given)."""
    dilation: int = 5
    """The radius (pixels) ``mask`` was dilated by from ``raw_mask``."""
    others: bool = False
    """Whether other objects may share ``objects``' pixels or the frame: ``with_object``
    picked one of several regions, or a box or pixel target named the region (what stands
    above the table in a box, or connected to a pixel, can take in a neighbour). False for
    the frame's only region and for a mask target's."""

    @property
    def up_C(self) -> np.ndarray:
        return self.plane_C[:3]

    @property
    def one_object(self) -> bool:
        """Whether the object regions are known to be one object's: the frame's only
        region, or a mask target's."""
        return len(self.objects) == 1 and not self.others

    def with_object(self, k: int) -> Segmentation:
        """The same plane with only object ``k`` in the mask."""
        raw = self.objects[k]
        r = self.dilation
        others = self.others or len(self.objects) > 1
        return Segmentation(_dilate(raw, r), raw, self.plane_C, self.height, [raw], r, others)


def _scale(frame: RgbdFrame, config: SegmentationConfig) -> float:
    return frame.depth.shape[1] / config.reference_width


def candidate_planes(frame: RgbdFrame, config: SegmentationConfig) -> list[np.ndarray]:
    """RANSAC planes, largest first, each oriented toward the camera; with a camera pose,
    only near-horizontal ones. Raises ``FrameError`` when there is none."""
    depth = frame.depth
    valid = np.isfinite(depth) & (depth > 0)
    if not valid.any():
        raise FrameError(
            "depth has no valid pixel (all NaN, zero or infinite); check the "
            "depth image and its units"
        )
    stride = max(1, int(round(config.stride * _scale(frame, config))))
    p_C, _ = point_cloud(depth, frame.K, stride=stride)
    if len(p_C) < 100:
        raise FrameError(f"depth has only {len(p_C)} valid points; too few to find a table")
    posed = not np.allclose(frame.X_WC.GetAsMatrix4(), np.eye(4))
    up_in_C = frame.X_WC.rotation().inverse().multiply(np.array([0.0, 0.0, 1.0]))
    o3d.utility.random.seed(config.seed)
    planes, rest, best_fraction = [], p_C, 0.0
    for _ in range(config.max_planes):
        if len(rest) < max(100, config.min_plane_fraction * len(p_C)):
            break
        z = float(np.median(rest[:, 2]))
        dist = max(config.plane_distance, config.noise_sigmas * float(depth_noise_sigma(z)))
        inliers = _ransac_inliers(rest, dist, config)
        if inliers.sum() / len(p_C) < config.min_plane_fraction:
            best_fraction = max(best_fraction, inliers.sum() / len(p_C))
            break
        plane, inliers = _settle(rest, inliers, dist, config.refits)
        fraction = inliers.sum() / len(p_C)
        best_fraction = max(best_fraction, fraction)
        if fraction < config.min_plane_fraction:
            break
        if plane[3] < 0:  # the camera (origin) must be on the positive side
            plane = -plane
        same = any(same_surface(plane, rest[inliers].mean(axis=0), q) for q in planes)
        if not same and _table_like(plane, posed, up_in_C, config):
            planes.append(plane)
        rest = rest[~inliers]
    if not planes:
        what = "near-horizontal " if posed else ""
        raise FrameError(
            f"no table plane: no {what}plane holds {config.min_plane_fraction:.0%} of the "
            f"{len(p_C)} depth points (best {best_fraction:.0%}); the view must show the "
            "supporting surface (or lower min_plane_fraction)"
        )
    return planes


def same_surface(plane: np.ndarray, centre: np.ndarray, other: np.ndarray) -> bool:
    """Whether ``plane``, fitted to points centred at ``centre``, is a second fit of the
    surface of ``other`` (a table is seldom flat to the millimetre, and a depth camera bends
    it a little): near-parallel (8 deg), and the centre within 5 cm of ``other``.

    (Comparing the planes' offsets, their distances at the camera's origin, let a refit
    3 deg off pass for a new plane: a metre from the camera two such planes lie 5 cm apart.
    On m2t2_real/03 that made a second candidate 5 cm above the table, which won, and
    whether RANSAC's sample found it decided the support plane.)"""
    parallel = abs(float(plane[:3] @ other[:3])) > np.cos(np.radians(8))
    return parallel and abs(float(other[:3] @ centre + other[3])) < 0.05


def _ransac_inliers(points: np.ndarray, dist: float, config: SegmentationConfig) -> np.ndarray:
    """(N,) bool: the inliers of the largest plane RANSAC finds in ``points`` (open3d),
    searched for on at most ``config.ransac_points`` of them (see there)."""
    step = 1
    if config.ransac_points > 0 and len(points) > config.ransac_points:
        step = int(np.ceil(len(points) / config.ransac_points))
    sample = points[::step]
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sample))
    with _one_open3d_thread():
        model, idx = cloud.segment_plane(dist, 3, config.ransac_iterations)
    if step == 1:
        inliers = np.zeros(len(points), bool)
        inliers[np.asarray(idx, dtype=np.int64)] = True
        return inliers
    n = np.asarray(model, dtype=np.float64)
    return np.abs(points @ n[:3] + n[3]) <= dist * np.linalg.norm(n[:3])


@contextlib.contextmanager
def _one_open3d_thread():
    """open3d on one thread: its parallel RANSAC draws its hypotheses in an order that
    depends on the threads' timing, so the seed alone does not fix the plane."""
    before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(before)


def _settle(
    points: np.ndarray, inliers: np.ndarray, dist: float, refits: int
) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares plane of ``inliers``, refitted ``refits`` times to the points
    within ``dist`` of the last fit (or until they no longer change): (plane, inliers)."""
    plane = _refit(points[inliers])
    for _ in range(refits - 1):
        new = np.abs(points @ plane[:3] + plane[3]) <= dist
        if new.sum() < 3 or np.array_equal(new, inliers):
            break
        inliers = new
        plane = _refit(points[inliers])
    return plane, inliers


def _refit(points: np.ndarray) -> np.ndarray:
    """The least-squares plane of RANSAC's inliers (the sample's plane is noisier, and
    differs between resolutions): the normal is the direction of least spread, the
    smallest eigenvector of the points' scatter matrix."""
    c = points.mean(0)
    d = points - c
    n = np.linalg.eigh(d.T @ d)[1][:, 0]
    return np.array([*n, -n @ c])


def _table_like(plane, posed: bool, up_in_C: np.ndarray, config: SegmentationConfig) -> bool:
    """Whether a plane can be a table seen from the camera (see the config's fields)."""
    n = plane[:3]
    if posed:
        tilt = np.degrees(np.arccos(np.clip(n @ up_in_C, -1, 1)))
        return tilt <= config.max_tilt_deg
    # A table's normal seen by a camera tilted down by t and rolled by r:
    # (sin r cos t, -cos r cos t, -sin t) in the optical frame (x right, y down, z ahead).
    roll = np.degrees(np.arcsin(np.clip(abs(n[0]), 0, 1)))
    tilt = np.degrees(np.arctan2(-n[2], -n[1]))
    lo, hi = config.view_tilt_deg
    return roll <= config.max_roll_deg and lo <= tilt <= hi


def fit_table_plane(frame: RgbdFrame, config: SegmentationConfig) -> np.ndarray:
    """The largest candidate plane (``candidate_planes``)."""
    return candidate_planes(frame, config)[0]


def _heights(frame: RgbdFrame, plane: np.ndarray) -> np.ndarray:
    """Each pixel's height above ``plane`` (NaN without depth): for the point z (x', y', 1)
    seen by pixel (u, v), n . p + d = z (n_x x'(u) + n_y y'(v) + n_z) + d."""
    h, w = frame.depth.shape
    K = frame.K
    z = frame.depth.astype(np.float64)
    z = np.where(z > 0, z, np.nan)
    a = plane[0] * (np.arange(w) - K[0, 2]) / K[0, 0]
    b = plane[1] * (np.arange(h) - K[1, 2]) / K[1, 1] + plane[2]
    return z * (a[None, :] + b[:, None]) + plane[3]


class _PlaneView:
    """One candidate plane's heights, above-table pixels and object regions."""

    def __init__(self, frame: RgbdFrame, plane: np.ndarray, config: SegmentationConfig):
        self.plane = plane
        self.height = _heights(frame, plane)
        finite = np.isfinite(self.height)
        z = np.where(finite, frame.depth, 0.0)
        sigma = config.noise_sigmas * depth_noise_sigma(z)
        self.min_height = np.maximum(config.min_height, sigma)
        self.above = finite & (self.height > self.min_height) & (self.height < config.max_height)
        self.inliers = np.abs(self.height) < np.maximum(config.plane_distance, sigma)
        self.valid = finite
        self.scale = _scale(frame, config)
        self.min_blob = config.min_blob_pixels * self.scale**2
        self.config = config

    @functools.cached_property
    def regions(self) -> list[np.ndarray]:
        """The object regions standing on the plane (only a scene without a target needs
        them)."""
        c, s = self.config, self.scale
        return _regions(self.above, self.inliers, self.valid, c, s, self.min_blob)


def _open(m: np.ndarray) -> np.ndarray:
    return cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)) > 0


def _regions(
    above: np.ndarray,
    inliers: np.ndarray,
    valid: np.ndarray,
    config: SegmentationConfig,
    scale: float,
    min_blob: float,
) -> list[np.ndarray]:
    """Connected regions above the plane that stand on it, largest first: large enough
    and ringed by table (plane inliers make up most of the valid pixels around them)."""
    m = _open(above).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    h, w = above.shape
    pad = int(round(8 * scale))
    k = 2 * int(round(7 * scale)) + 1
    ring_kernel = np.ones((k, k), np.uint8)
    keep = []
    for i in range(1, n):
        a = stats[i, cv2.CC_STAT_AREA]
        if a < min_blob:
            continue
        x, y, bw, bh = stats[i, :4]
        at_border = x == 0 or y == 0 or x + bw == w or y + bh == h
        if at_border and config.drop_border_regions:
            continue
        x0, y0, x1, y1 = (
            max(x - pad, 0),
            max(y - pad, 0),
            min(x + bw + pad, w),
            min(y + bh + pad, h),
        )
        blob = labels[y0:y1, x0:x1] == i
        ring = (cv2.dilate(blob.astype(np.uint8), ring_kernel) > 0) & ~blob
        ring &= valid[y0:y1, x0:x1] & ~above[y0:y1, x0:x1]
        if ring.sum() == 0:
            continue
        if float(inliers[y0:y1, x0:x1][ring].mean()) >= config.ring_fraction:
            keep.append((a, i))
    keep.sort(key=lambda t: -t[0])
    return [labels == i for _, i in keep]


def _dilate(raw: np.ndarray, r: int) -> np.ndarray:
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    return cv2.dilate(raw.astype(np.uint8), kernel) > 0


def _target_object(view: _PlaneView, region: np.ndarray, target: Target, scale: float):
    """The target's pixels above the plane (None when nothing there stands above it)."""
    if target.at is not None:
        # The connected above-table region that holds the pixel (or the nearest one
        # within a few pixels: a click on the object's edge or on a depth hole).
        n, labels = cv2.connectedComponents(_open(view.above).astype(np.uint8), connectivity=8)
        r = int(round(10 * scale))
        u, v = int(target.at[0]), int(target.at[1])
        h, w = region.shape
        win = labels[max(v - r, 0) : v + r + 1, max(u - r, 0) : u + r + 1]
        ids = win[win > 0]
        if ids.size == 0:
            return None
        k = labels[v, u] if labels[v, u] > 0 else np.bincount(ids).argmax()
        obj = labels == k
    else:
        obj = _open(view.above & region)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(obj.astype(np.uint8), 8)
        big = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= view.min_blob / 4]
        obj = np.isin(labels, big)
    return obj if obj.sum() >= view.min_blob / 4 else None


def segment_object(
    frame: RgbdFrame, config: SegmentationConfig | None = None, target: Target | None = None
) -> Segmentation:
    """The dilated mask of everything standing on the table, or of the ``target``.

    The support plane is the candidate plane with the most object pixels standing on it;
    with a target, the one with the most of the target's pixels above it."""
    config = config or SegmentationConfig()
    planes = candidate_planes(frame, config)
    s = _scale(frame, config)
    region = target.region(frame.depth.shape) if target is not None else None
    best, best_score = None, -1.0
    for plane in planes:
        view = _PlaneView(frame, plane, config)
        if target is None:
            obj = None
            score = float(sum(r.sum() for r in view.regions))
        else:
            obj = _target_object(view, region, target, s)
            # The target must stand on the plane: pixels above it, and ringed objects
            # (the regions) on it count for the plane too.
            score = -1.0 if obj is None else float(obj.sum())
        # Larger planes come first; a later one must do clearly better to replace them.
        if best is None or score > 1.2 * best_score:
            best, best_score, best_obj = view, score, obj
    view = best
    dilation = max(1, int(round(config.dilation * s)))
    if target is not None:
        if best_obj is None:
            where = f"at pixel {target.at}" if target.at is not None else "in the target region"
            raise FrameError(
                f"no object {where}: nothing there stands more than "
                f"{1000 * config.min_height:.0f} mm above the table plane; point at an object"
            )
        objects = [best_obj]
    else:
        objects = view.regions
        if config.keep == "largest":
            objects = objects[:1]
        if not objects:
            raise FrameError(
                "no object above the table: nothing stands more than "
                f"{1000 * config.min_height:.0f} mm above the fitted plane"
            )
    raw = np.any(objects, axis=0)
    return Segmentation(
        mask=_dilate(raw, dilation),
        raw_mask=raw,
        plane_C=view.plane,
        height=view.height,
        objects=objects,
        dilation=dilation,
        others=target is not None and target.mask is None,
    )
