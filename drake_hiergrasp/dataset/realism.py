"""Making rendered training frames look like real ones.

Features learned on the renders failed on real RGB-D frames: every render came from one head
camera pose, through one lens, with perfect depth and the same exposure. Real cameras sit
at other distances and tilts, and their depth has a structured-light sensor's faults. This
module draws, per scene, what the dataset generator varies (each part switchable by its
``DatasetConfig`` field so that an ablation can turn it off):

- ``CameraRanges`` / ``sample_camera``: the camera's distance to and tilt over the target,
  a little azimuth and roll, and the focal length and principal point;
- ``AppearanceRanges``: the table's texture, the background colour, a floor and a wall
  (``sample_room``) and, applied to the
  rendered colour image (``apply_exposure``), exposure gain, gamma, white balance and pixel
  noise.

The depth faults are ``drake_hiergrasp.sensing.depth_noise``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import cv2
import numpy as np
from pydrake.common.schema import Transform
from pydrake.geometry import Role
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraConfig

from drake_hiergrasp.scene.appearance import TABLE_KINDS
from drake_hiergrasp.scene.scenario import RoomConfig
from drake_hiergrasp.sensing.views import look_at


@dataclass
class CameraRanges:
    """Ranges the camera of each scene is drawn from. The default ranges cover the real
    RGB-D frames of the real-frame benchmark (``drake_hiergrasp.real_frames``) with some
    margin."""

    enabled: bool = True
    """Draw the camera per scene (False: R2's head camera as in the scenario)."""
    distance: list[float] = field(default_factory=lambda: [0.45, 1.1])
    """Distance from the camera's optical centre to the aim point (m)."""
    tilt_deg: list[float] = field(default_factory=lambda: [30.0, 70.0])
    """Angle of the optical axis below the table plane (deg; 90 looks straight down)."""
    azimuth_deg: float = 15.0
    """The camera's direction from the aim point, seen from above, differs from the head
    camera's by up to this (deg). Kept small because the demonstrations' front and left
    are the camera's."""
    roll_deg: float = 8.0
    """Rotation about the optical axis from a level horizon, up to this (deg)."""
    aim_jitter: float = 0.05
    """The aim point is the target's centre moved by up to this in x and y (m), so the
    target is not always mid-image."""
    focal_scale: list[float] = field(default_factory=lambda: [0.9, 1.1])
    """Focal length as a fraction of the scenario camera's (fx; field of view jitter)."""
    aspect_jitter: float = 0.01
    """fy = fx * (1 + u), |u| up to this."""
    principal_point_px: float = 8.0
    """Principal point moved from the scenario's by up to this in x and y (px)."""
    hide_robot: bool = True
    """Remove R2 from the camera's view: a camera drawn away from R2's head would otherwise
    see its head and torso from the inside; the real frames have no robot."""


@dataclass
class AppearanceRanges:
    """Per-scene appearance: the table, the background and the colour camera's exposure."""

    table_textures: list[str] = field(default_factory=lambda: ["wood", "photo", "plain"])
    """Kinds the table texture is drawn from (``scene.textures.table_texture``); empty: the
    scenario's table texture (the fixed light wood)."""
    table_texture_variants: int = 16
    """Variants (seeds) per kind, so the cached textures stay few."""
    background: bool = True
    """Draw the renderer's background colour (False: the scenario's)."""
    room: bool = True
    """Draw a textured floor and, with ``wall_probability``, a wall beyond the table, so
    cameras see surfaces with depth there as real ones do (False: the scenario's room)."""
    wall_probability: float = 0.7
    """Chance of a wall in a scene with a drawn room."""
    wall_distance: list[float] = field(default_factory=lambda: [0.3, 2.0])
    """Range of the wall's distance beyond the table's far edge (m)."""
    exposure: bool = True
    """Apply gain, gamma, white balance and pixel noise to the colour image."""
    gain: list[float] = field(default_factory=lambda: [0.75, 1.25])
    """Exposure gain range (multiplies linear intensity)."""
    gamma: list[float] = field(default_factory=lambda: [0.8, 1.25])
    """Gamma range (out = in ** gamma on [0, 1])."""
    white_balance: float = 0.06
    """Per-channel gain differs from 1 by up to this."""
    pixel_noise: list[float] = field(default_factory=lambda: [0.0, 3.0])
    """Standard deviation range of Gaussian pixel noise (levels of 255)."""


def sample_camera(
    rng: np.random.Generator,
    ranges: CameraRanges,
    base: CameraConfig,
    X_WH: RigidTransform,
    aim_W: np.ndarray,
) -> tuple[CameraConfig, RigidTransform]:
    """A camera config (pose relative to the head camera frame, intrinsics) for one scene.

    X_WH: the head camera's frame in the world (the sensor's parent frame and the
    direction the camera looks from). aim_W: the point to look at (m, world). Returns the
    config and the optical frame's pose X_WC.
    """
    aim = np.asarray(aim_W, float).copy()
    aim[:2] += rng.uniform(-ranges.aim_jitter, ranges.aim_jitter, 2)
    d = rng.uniform(*ranges.distance)
    tilt = np.radians(rng.uniform(*ranges.tilt_deg))
    away = X_WH.translation()[:2] - aim[:2]
    azimuth = np.arctan2(away[1], away[0]) + np.radians(
        rng.uniform(-ranges.azimuth_deg, ranges.azimuth_deg)
    )
    eye = aim + d * np.array(
        [np.cos(tilt) * np.cos(azimuth), np.cos(tilt) * np.sin(azimuth), np.sin(tilt)]
    )
    X_WC = look_at(eye, aim)
    roll = np.radians(rng.uniform(-ranges.roll_deg, ranges.roll_deg))
    X_WC = X_WC @ RigidTransform(RotationMatrix.MakeZRotation(roll))
    fx = base.focal_x() * rng.uniform(*ranges.focal_scale)
    fy = fx * (1 + rng.uniform(-ranges.aspect_jitter, ranges.aspect_jitter))
    cx, cy = np.asarray(base.principal_point()) + rng.uniform(
        -ranges.principal_point_px, ranges.principal_point_px, 2
    )
    config = copy.deepcopy(base)  # a Drake struct, not a dataclass
    config.focal = CameraConfig.FocalLength(x=float(fx), y=float(fy))
    config.center_x, config.center_y = float(cx), float(cy)
    config.X_PB = Transform(X_WH.inverse() @ X_WC)
    return config, X_WC


def sample_background(rng: np.random.Generator) -> list[float]:
    """A muted random colour (RGB in [0, 1]), as walls and floors behind a table are."""
    hsv = np.uint8([[[rng.integers(0, 180), rng.integers(0, 120), rng.integers(40, 235)]]])
    return [float(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0] / 255.0]


def sample_room(rng: np.random.Generator, ranges: AppearanceRanges, variants: int) -> RoomConfig:
    """A floor (any table texture kind) and maybe a wall (photo or plain)."""
    room = RoomConfig(
        floor=TABLE_KINDS[int(rng.integers(len(TABLE_KINDS)))],
        floor_seed=int(rng.integers(variants)),
    )
    if rng.uniform() < ranges.wall_probability:
        room.wall = ("photo", "plain")[int(rng.integers(2))]
        room.wall_seed = int(rng.integers(variants))
        room.wall_distance = float(rng.uniform(*ranges.wall_distance))
    return room


def apply_exposure(
    color: np.ndarray, rng: np.random.Generator, ranges: AppearanceRanges
) -> np.ndarray:
    """``color`` (H, W, 3 uint8 RGB) through a random gain, gamma, white balance and noise."""
    gain = rng.uniform(*ranges.gain)
    gamma = rng.uniform(*ranges.gamma)
    balance = 1 + rng.uniform(-ranges.white_balance, ranges.white_balance, 3)
    sigma = rng.uniform(*ranges.pixel_noise)
    x = color.astype(np.float32) / 255.0
    x = np.clip(x * (gain * balance).astype(np.float32), 0.0, 1.0) ** np.float32(gamma)
    x = x * 255.0
    if sigma > 0:
        x = x + rng.normal(0.0, sigma, x.shape).astype(np.float32)
    return np.clip(np.round(x), 0, 255).astype(np.uint8)


def hide_from_cameras(scene, model) -> None:
    """Removes the perception role from every geometry of ``model`` (before a context is
    allocated): cameras then render the scene without it."""
    plant, scene_graph = scene.plant, scene.scene_graph
    for body_index in plant.GetBodyIndices(model):
        frame_id = plant.GetBodyFrameIdIfExists(body_index)
        if frame_id is not None:
            scene_graph.RemoveRole(plant.get_source_id(), frame_id, Role.kPerception)


__all__ = [
    "AppearanceRanges",
    "CameraRanges",
    "apply_exposure",
    "hide_from_cameras",
    "sample_background",
    "sample_camera",
    "sample_room",
]
