"""A structured-light depth sensor's faults, applied to a rendered (perfect) depth image.

Renders give exact depth everywhere; a Primesense/Kinect-like camera does not. This model adds,
in this order, each fault switchable by its config field:

1. flying pixels: some pixels on a depth discontinuity take a depth between the foreground and
   the background (the sensor's window straddles the edge);
2. axial noise: Gaussian, with a standard deviation growing quadratically with distance,
   ``sigma(z) = axial_sigma_base + axial_sigma_quadratic * (z - axial_sigma_z0) ** 2``
   (the form of Nguyen, Izadi and Lovell, "Modeling Kinect sensor noise", 3DIMPVT 2012);
3. disparity quantisation: the depth is computed from a disparity measured in steps of
   ``disparity_step_px`` over a baseline ``baseline`` at the frame's focal length, so depth
   comes in steps of ``z**2 * step / (fx * baseline)``;
4. missing pixels: a ragged band along depth discontinuities, blobs on dark (low intensity)
   surfaces and on specular highlights (small saturated spots), a few random holes, and
   everything out of range.

Missing pixels are NaN, as in ``RgbdFrame`` (``sensing.rgbd``); downstream code treats NaN and
non-positive depth alike as invalid, so real frames that use 0 work too. Input pixels that are
already invalid (non-finite or <= 0) stay NaN. The result depends only on the inputs and the
state of ``rng``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass
class DepthNoiseConfig:
    """Parameters of the sensor-fault model. Lengths in metres, image sizes in pixels,
    probabilities in [0, 1]. Setting a fault's probability, width or sigma to 0 turns it off;
    ``enabled = False`` turns the whole model off."""

    enabled: bool = True
    """Apply the model at all (False: the depth is returned unchanged)."""
    axial_sigma_base: float = 0.0012
    """Axial noise standard deviation at ``axial_sigma_z0`` (m); 0 together with
    ``axial_sigma_quadratic`` = 0 turns the noise off."""
    axial_sigma_quadratic: float = 0.0019
    """Growth of the axial standard deviation with distance (m per m^2)."""
    axial_sigma_z0: float = 0.4
    """Distance at which the axial standard deviation is smallest (m)."""
    noise_correlation_px: float = 0.0
    """Spatial correlation (Gaussian sigma, px) of the axial noise; 0: independent pixels.
    The marginal standard deviation is sigma(z) either way."""
    baseline: float = 0.075
    """Projector-to-camera baseline (m) of the disparity quantisation."""
    disparity_step_px: float = 0.125
    """Disparity resolution (px, at the frame's focal length fx); 0: no quantisation."""
    edge_jump: float = 0.03
    """A depth difference between neighbouring pixels above ``edge_jump + edge_jump_relative
    * z`` (m) is a discontinuity; so is a valid pixel next to a missing one."""
    edge_jump_relative: float = 0.02
    """Part of the discontinuity threshold proportional to depth (m per m)."""
    edge_band_px: list[float] = field(default_factory=lambda: [1.0, 3.5])
    """Width range (px) of the band along discontinuities where pixels may go missing; the
    width varies smoothly along the edge within this range (a ragged border)."""
    edge_dropout_probability: float = 0.7
    """Chance that a pixel inside the edge band goes missing."""
    flying_pixel_probability: float = 0.25
    """Chance that a pixel right at a discontinuity (between two valid surfaces) becomes a
    flying pixel: its depth is drawn uniformly between the nearer and the farther surface.
    Flying pixels are not dropped by the edge band."""
    dark_intensity: float = 0.1
    """Colour intensity (mean of R, G, B in [0, 1]) below which a surface counts as dark."""
    dark_dropout_probability: float = 0.5
    """Chance that a dark pixel goes missing (in blobs of ``blob_px``)."""
    bright_intensity: float = 0.95
    """Colour intensity above which a pixel may be a specular highlight."""
    highlight_contrast: float = 0.1
    """A bright pixel is a highlight (not a white surface) when it is at least this much
    brighter than the mean intensity around it (a Gaussian of ``highlight_scale_px``)."""
    highlight_scale_px: float = 15.0
    """Size (Gaussian sigma, px) of the surroundings a highlight is compared with."""
    bright_dropout_probability: float = 0.5
    """Chance that a highlight pixel goes missing (in blobs of ``blob_px``)."""
    blob_px: float = 2.0
    """Spatial scale (Gaussian sigma, px) of the dark/bright dropout blobs."""
    holes: list[int] = field(default_factory=lambda: [0, 6])
    """Number of random round holes per frame, inclusive range."""
    hole_radius_px: list[float] = field(default_factory=lambda: [1.0, 5.0])
    """Radius range of the random holes (px)."""
    min_range: float = 0.3
    """Depths nearer than this are missing (m)."""
    max_range: float = 5.0
    """Depths farther than this are missing (m)."""


def axial_sigma(z: np.ndarray | float, config: DepthNoiseConfig) -> np.ndarray:
    """The axial noise standard deviation (m) at depth ``z`` (m)."""
    z = np.asarray(z, float)
    return config.axial_sigma_base + config.axial_sigma_quadratic * (z - config.axial_sigma_z0) ** 2


def quantisation_step(z: np.ndarray | float, fx: float, config: DepthNoiseConfig) -> np.ndarray:
    """The depth step (m) at depth ``z`` (m) of one disparity step at focal length ``fx`` (px)."""
    z = np.asarray(z, float)
    return z**2 * config.disparity_step_px / (fx * config.baseline)


def _erf(x: np.ndarray) -> np.ndarray:
    # Abramowitz & Stegun 7.1.26 (error below 2e-7): numpy has no erf and scipy is not a
    # dependency.
    s = np.sign(x)
    x = np.abs(x)
    t = 1.0 / (1.0 + 0.3275911 * x)
    a1, a2, a3, a4, a5 = 0.254829592, -0.284496736, 1.421413741, -1.453152027, 1.061405429
    poly = t * (a1 + t * (a2 + t * (a3 + t * (a4 + t * a5))))
    return s * (1.0 - poly * np.exp(-x * x))


def _smooth_uniform(shape, sigma_px: float, rng: np.random.Generator) -> np.ndarray:
    """A random field, uniform on [0, 1) at each pixel, spatially correlated over
    ``sigma_px``: thresholding it at p marks a fraction p of the pixels, in blobs."""
    g = rng.standard_normal(shape).astype(np.float32)
    if sigma_px > 0:
        g = cv2.GaussianBlur(g, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT)
        g /= max(float(g.std()), 1e-12)
    return 0.5 * (1.0 + _erf(g.astype(np.float64) / np.sqrt(2.0)))


def _neighbour_extremes(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: the smallest and largest valid depth among it and its 8 neighbours."""
    big = np.float32(1e6)
    kernel = np.ones((3, 3), np.uint8)
    lo = cv2.erode(np.where(np.isfinite(z), z, big).astype(np.float32), kernel)
    hi = cv2.dilate(np.where(np.isfinite(z), z, -big).astype(np.float32), kernel)
    return lo, hi


def apply_depth_noise(
    depth: np.ndarray,
    color: np.ndarray | None,
    K: np.ndarray,
    rng: np.random.Generator,
    config: DepthNoiseConfig | None = None,
) -> np.ndarray:
    """A copy of ``depth`` with the sensor faults of ``config`` (see the module docstring).

    depth: (H, W) float metres along the optical axis, invalid pixels non-finite or <= 0.
    color: (H, W, 3) uint8 RGB registered to ``depth``, or None (no intensity dropouts).
    K: (3, 3) intrinsics (fx sets the quantisation step). Returns (H, W) of depth's dtype,
    NaN where the sensor gives no return.
    """
    config = config or DepthNoiseConfig()
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {depth.shape}")
    if not config.enabled:
        return depth.copy()
    out_dtype = depth.dtype if depth.dtype in (np.float32, np.float64) else np.float32
    z0 = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float32)
    valid = np.isfinite(z0)
    h, w = z0.shape
    z = z0.astype(np.float64)

    # Discontinuities, found on the clean depth: the largest jump to a valid 4-neighbour.
    lo, hi = _neighbour_extremes(z0)
    padded = np.pad(z0, 1, constant_values=np.nan)
    jump = np.zeros((h, w), np.float32)
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        neighbour = padded[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]
        jump = np.fmax(jump, np.abs(neighbour - z0))  # fmax skips the NaNs of invalid pixels
    threshold = config.edge_jump + config.edge_jump_relative * np.where(valid, z0, 0.0)
    edge = valid & (jump > threshold)
    # A valid pixel beside a missing one (silhouette against no return) is an edge too, but it
    # cannot fly: there is no second surface.
    beside_missing = valid & (cv2.erode(valid.astype(np.uint8), np.ones((3, 3), np.uint8)) == 0)

    # 1. Flying pixels: between the nearest and farthest surface around them.
    flying = np.zeros((h, w), bool)
    if config.flying_pixel_probability > 0 and edge.any():
        flying = edge & (rng.uniform(size=(h, w)) < config.flying_pixel_probability)
        t = rng.uniform(0.1, 0.9, size=(h, w))
        z = np.where(flying, lo + t * (hi - lo), z)

    # 2. Axial noise.
    if config.axial_sigma_base > 0 or config.axial_sigma_quadratic > 0:
        n = rng.standard_normal((h, w)).astype(np.float32)
        if config.noise_correlation_px > 0:
            n = cv2.GaussianBlur(n, (0, 0), config.noise_correlation_px)
            n /= max(float(n.std()), 1e-12)
        z = z + axial_sigma(np.where(valid, z, config.axial_sigma_z0), config) * n

    # 3. Disparity quantisation.
    if config.disparity_step_px > 0:
        fb = float(K[0, 0]) * config.baseline
        disparity = fb / np.where(valid & (z > 0), z, np.inf)
        steps = np.round(disparity / config.disparity_step_px)
        z = np.where(steps > 0, fb / (np.maximum(steps, 1) * config.disparity_step_px), np.nan)

    # 4. Missing pixels.
    missing = ~valid
    lo_w, hi_w = config.edge_band_px
    if config.edge_dropout_probability > 0 and hi_w > 0 and (edge | beside_missing).any():
        seeds = (edge | beside_missing).astype(np.uint8)
        dist = cv2.distanceTransform(1 - seeds, cv2.DIST_L2, 3)  # 0 on the edge itself
        width = lo_w + (hi_w - lo_w) * _smooth_uniform((h, w), 6.0, rng)
        band = dist < width
        missing |= band & ~flying & (rng.uniform(size=(h, w)) < config.edge_dropout_probability)
    if color is not None and color.shape[:2] == (h, w):
        intensity = color.astype(np.float32).mean(axis=2) / 255.0
        for threshold_i, p, is_dark in (
            (config.dark_intensity, config.dark_dropout_probability, True),
            (config.bright_intensity, config.bright_dropout_probability, False),
        ):
            if p <= 0:
                continue
            if is_dark:
                region = intensity < threshold_i
            else:
                around = cv2.GaussianBlur(intensity, (0, 0), config.highlight_scale_px)
                region = (intensity > threshold_i) & (
                    intensity - around > config.highlight_contrast
                )
            if region.any():
                missing |= region & (_smooth_uniform((h, w), config.blob_px, rng) < p)
    n_lo, n_hi = config.holes
    if n_hi > 0:
        mask = np.zeros((h, w), np.uint8)
        for _ in range(int(rng.integers(n_lo, n_hi + 1))):
            cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
            r = float(rng.uniform(*config.hole_radius_px))
            cv2.circle(mask, (cx, cy), max(1, int(round(r))), 1, -1)
        missing |= mask > 0
    with np.errstate(invalid="ignore"):
        missing |= ~np.isfinite(z) | (z < config.min_range) | (z > config.max_range)
    return np.where(missing, np.nan, z).astype(out_dtype)


__all__ = ["DepthNoiseConfig", "apply_depth_noise", "axial_sigma", "quantisation_step"]
