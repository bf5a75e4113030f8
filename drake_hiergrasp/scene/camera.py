"""The head camera as the scene sees it: its intrinsics, and whether it sees the table.

Checks a scenario before anything is rendered; the sensor itself is added by
``drake_hiergrasp.sensing.rgbd``.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.sensors import CameraConfig

from drake_hiergrasp.errors import SceneError
from drake_hiergrasp.robot.r2 import CAMERA_FRAME


def intrinsics_matrix(config: CameraConfig) -> np.ndarray:
    """K of a Drake ``CameraConfig``."""
    cx, cy = config.principal_point()
    return np.array([[config.focal_x(), 0, cx], [0, config.focal_y(), cy], [0, 0, 1.0]])


def check_camera_sees_table(scene) -> None:
    """Raises ``SceneError`` when no pixel of the head camera's image hits the table top."""
    cfg = scene.scenario.camera
    plant = scene.plant
    frame = plant.GetFrameByName(CAMERA_FRAME)
    X_WC = frame.CalcPoseInWorld(plant.CreateDefaultContext()) @ cfg.X_PB.GetDeterministicValue()
    K = intrinsics_matrix(cfg)
    cols, rows = np.meshgrid(np.linspace(0, cfg.width - 1, 33), np.linspace(0, cfg.height - 1, 25))
    rays_C = np.stack(
        [
            (cols.ravel() - K[0, 2]) / K[0, 0],
            (rows.ravel() - K[1, 2]) / K[1, 1],
            np.ones(cols.size),
        ],
        axis=1,
    )
    rays_W = X_WC.rotation().multiply(rays_C.T).T
    o = X_WC.translation()
    down = rays_W[:, 2] < -1e-9
    t = (scene.table_top_z - o[2]) / np.where(down, rays_W[:, 2], -1.0)
    hit = o[None, :2] + t[:, None] * rays_W[:, :2]
    table = scene.scenario.table
    lo = np.array(table.center_xy) - np.array(table.size[:2]) / 2
    hi = np.array(table.center_xy) + np.array(table.size[:2]) / 2
    inside = down & (t > cfg.z_near) & (t * np.linalg.norm(rays_W, axis=1) < cfg.z_far)
    inside &= (hit >= lo).all(axis=1) & (hit <= hi).all(axis=1)
    if not inside.any():
        raise SceneError(
            "camera: the head camera sees no table (neck pose "
            f"{scene.scenario.r2.neck_deg} deg, table at {table.center_xy}); tilt the neck "
            "down (r2.neck_deg) or move the table in front of the robot"
        )
