"""The depth sensor-fault model: its statistics on synthetic planes and edges."""

import dataclasses

import numpy as np
import pytest

from drake_hiergrasp.sensing.depth_noise import (
    DepthNoiseConfig,
    apply_depth_noise,
    axial_sigma,
    quantisation_step,
)

H, W = 480, 640
K = np.array([[589.0, 0, 319.5], [0, 589.0, 239.5], [0, 0, 1]])


def only(**kwargs) -> DepthNoiseConfig:
    """A config with every fault off except those given."""
    off = DepthNoiseConfig(
        axial_sigma_base=0.0,
        axial_sigma_quadratic=0.0,
        disparity_step_px=0.0,
        edge_dropout_probability=0.0,
        flying_pixel_probability=0.0,
        dark_dropout_probability=0.0,
        bright_dropout_probability=0.0,
        holes=[0, 0],
        min_range=0.0,
        max_range=np.inf,
    )
    return dataclasses.replace(off, **kwargs)


def plane(z: float) -> np.ndarray:
    return np.full((H, W), z, np.float32)


def step_scene(near=0.6, far=1.0) -> np.ndarray:
    """A square at ``near`` in front of a wall at ``far``."""
    d = plane(far)
    d[140:340, 220:420] = near
    return d


def gray(level: int) -> np.ndarray:
    return np.full((H, W, 3), level, np.uint8)


@pytest.mark.parametrize("z", [0.5, 1.0])
def test_axial_noise_std_follows_the_model(z):
    cfg = DepthNoiseConfig()
    noisy_cfg = only(
        axial_sigma_base=cfg.axial_sigma_base, axial_sigma_quadratic=cfg.axial_sigma_quadratic
    )
    out = apply_depth_noise(plane(z), gray(128), K, np.random.default_rng(0), noisy_cfg)
    assert np.isfinite(out).all()
    model = float(axial_sigma(z, noisy_cfg))
    assert abs(out.mean() - z) < 0.1 * model
    assert abs(out.std() - model) < 0.2 * model
    # The model's own numbers: about 1.2 mm at 0.5 m, growing quadratically.
    assert 0.0011 < float(axial_sigma(0.5, cfg)) < 0.0013
    assert axial_sigma(1.0, cfg) > axial_sigma(0.5, cfg)


def test_correlated_noise_keeps_its_std():
    cfg = only(axial_sigma_base=0.002, noise_correlation_px=2.0)
    out = apply_depth_noise(plane(0.8), None, K, np.random.default_rng(1), cfg)
    assert abs(out.std() - 0.002) < 0.2 * 0.002


def test_depth_is_quantised_in_disparity_steps():
    cfg = only(disparity_step_px=0.125)
    ramp = np.tile(np.linspace(0.5, 1.0, W, dtype=np.float32), (H, 1))
    out = apply_depth_noise(ramp, None, K, np.random.default_rng(0), cfg)
    fb = K[0, 0] * cfg.baseline
    steps = fb / out.astype(np.float64) / cfg.disparity_step_px
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)
    # Rounding moves a depth by at most half a step, and the step is z^2 s / (f b).
    assert np.all(np.abs(out - ramp) <= 0.5 * quantisation_step(ramp, K[0, 0], cfg) * 1.01)
    levels = np.unique(out[0])
    near_one = np.diff(levels)[-5:].mean()
    assert near_one == pytest.approx(float(quantisation_step(1.0, K[0, 0], cfg)), rel=0.05)


def test_edge_dropouts_are_near_the_discontinuity_only():
    cfg = only(edge_dropout_probability=0.7, edge_band_px=[1.0, 3.5])
    depth = step_scene()
    out = apply_depth_noise(depth, gray(128), K, np.random.default_rng(2), cfg)
    missing = ~np.isfinite(out)
    rows, cols = np.mgrid[0:H, 0:W]
    # Distance (px) to the square's outline.
    inside = (rows >= 140) & (rows < 340) & (cols >= 220) & (cols < 420)
    d_out = np.maximum(np.maximum(140 - rows, rows - 339), np.maximum(220 - cols, cols - 419))
    d_in = np.minimum(np.minimum(rows - 140, 339 - rows), np.minimum(cols - 220, 419 - cols))
    dist = np.where(inside, d_in, d_out - 1)
    at_edge = dist == 0
    far = dist >= 8
    assert 0.5 < missing[at_edge].mean() < 0.85
    assert missing[far].mean() == 0.0
    assert missing[dist <= 3].mean() > 5 * missing[(dist > 3) & (dist < 8)].mean()
    # Where kept, depth is untouched (only the edge fault is on).
    np.testing.assert_array_equal(out[~missing], depth[~missing])


def test_dark_surfaces_lose_depth():
    cfg = only(dark_dropout_probability=0.6, dark_intensity=0.12)
    color = gray(150)
    color[:, : W // 2] = 12  # dark left half
    out = apply_depth_noise(plane(0.8), color, K, np.random.default_rng(3), cfg)
    missing = ~np.isfinite(out)
    assert missing[:, : W // 2].mean() == pytest.approx(0.6, abs=0.08)
    assert missing[:, W // 2 :].mean() == 0.0


def test_highlights_and_random_holes():
    color = gray(100)
    color[100:120, 100:120] = 255  # a small highlight on a grey surface
    color[:, 400:] = 255  # a white surface
    out = apply_depth_noise(
        plane(0.8), color, K, np.random.default_rng(4), only(bright_dropout_probability=0.5)
    )
    missing = ~np.isfinite(out)
    assert missing[100:120, 100:120].mean() == pytest.approx(0.5, abs=0.2)
    assert not missing[:, 440:].any()  # a white surface loses depth only along its border
    missing[100:120, 100:120] = False
    assert missing[:, :390].sum() == 0
    holes = only(holes=[3, 3], hole_radius_px=[4.0, 4.0])
    out = apply_depth_noise(plane(0.8), None, K, np.random.default_rng(5), holes)
    n = int((~np.isfinite(out)).sum())
    assert 0 < n <= 3 * 81  # three discs of radius 4 (81 px each), maybe overlapping


def test_flying_pixels_lie_between_the_two_surfaces():
    cfg = only(flying_pixel_probability=0.5)
    depth = step_scene(0.6, 1.0)
    out = apply_depth_noise(depth, None, K, np.random.default_rng(6), cfg)
    moved = out != depth
    assert np.isfinite(out).all()
    assert moved.sum() > 0.3 * 2 * (4 * 200)  # about half the pixels on both sides of the edge
    assert np.all((out[moved] > 0.6) & (out[moved] < 1.0))
    rows, cols = np.nonzero(moved)
    near_edge = np.isin(rows, [139, 140, 339, 340]) | np.isin(cols, [219, 220, 419, 420])
    assert near_edge.all()


def test_range_limits_and_invalid_input():
    depth = plane(0.8)
    depth[0, :10] = 0.2  # too near
    depth[1, :10] = 0.0  # missing, as real frames store it
    depth[2, :10] = np.nan
    out = apply_depth_noise(depth, None, K, np.random.default_rng(0), only(min_range=0.3))
    assert np.isnan(out[:3, :10]).all()
    assert np.isfinite(out[3:]).all()


def test_same_rng_gives_identical_depth_and_other_rng_differs():
    depth, color = step_scene(), gray(128)
    color[:100] = 5
    a = apply_depth_noise(depth, color, K, np.random.default_rng(9))
    b = apply_depth_noise(depth, color, K, np.random.default_rng(9))
    c = apply_depth_noise(depth, color, K, np.random.default_rng(10))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(np.nan_to_num(a), np.nan_to_num(c))
    assert a.dtype == np.float32 and a.shape == depth.shape


def test_all_faults_disabled_leaves_depth_unchanged():
    depth, color = step_scene(), gray(5)
    depth[0, 0] = np.nan
    off = apply_depth_noise(
        depth, color, K, np.random.default_rng(0), DepthNoiseConfig(enabled=False)
    )
    np.testing.assert_array_equal(off, depth)
    zero = apply_depth_noise(depth, color, K, np.random.default_rng(0), only())
    np.testing.assert_array_equal(zero, depth)
