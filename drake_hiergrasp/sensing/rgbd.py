"""The RGB-D sensor: Drake's ``RgbdSensor`` on R2's head camera, frames and point clouds.

A frame (``RgbdFrame``) is what every later stage consumes, whether it comes from the
simulated Asus camera, a dataset record or a real camera: color (H, W, 3) uint8 RGB, depth
(H, W) float32 metres with NaN where the sensor has no return, the intrinsics K (3 x 3)
and the camera pose X_WC (optical frame C: z forward, x right, y down).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, DiagramBuilder
from pydrake.systems.sensors import CameraConfig, RgbdSensor

from drake_hiergrasp.errors import FrameError, check_intrinsics, check_rigid
from drake_hiergrasp.robot.r2 import CAMERA_FRAME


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


def intrinsics_matrix(config: CameraConfig) -> np.ndarray:
    """K of a Drake ``CameraConfig``."""
    cx, cy = config.principal_point()
    return np.array([[config.focal_x(), 0, cx], [0, config.focal_y(), cy], [0, 0, 1.0]])


def add_rgbd_sensor(
    builder: DiagramBuilder,
    scene,
    config: CameraConfig | None = None,
    parent_frame: str = CAMERA_FRAME,
) -> RgbdSensor:
    """Adds Drake's ``RgbdSensor`` on R2's head camera frame (or ``parent_frame``).

    Ports: ``color_image``, ``depth_image_32f``, ``label_image``, ``body_pose_in_world``.
    ``config.X_PB`` is the sensor's pose in the parent frame.
    """
    config = config or scene.scenario.camera
    color_camera, depth_camera = config.MakeCameras()
    plant, scene_graph = scene.plant, scene.scene_graph
    frame = plant.GetFrameByName(parent_frame)
    frame_id = plant.GetBodyFrameIdOrThrow(frame.body().index())
    X_PB = frame.GetFixedPoseInBodyFrame() @ config.X_PB.GetDeterministicValue()
    sensor = builder.AddSystem(RgbdSensor(frame_id, X_PB, color_camera, depth_camera))
    sensor.set_name(config.name)
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor


def add_fixed_camera(
    builder: DiagramBuilder, scene, X_WB: RigidTransform, config: CameraConfig, name: str
) -> RgbdSensor:
    """A camera welded to the world (for overview pictures); B is its optical frame."""
    color_camera, depth_camera = config.MakeCameras()
    world_id = scene.scene_graph.world_frame_id()
    sensor = builder.AddSystem(RgbdSensor(world_id, X_WB, color_camera, depth_camera))
    sensor.set_name(name)
    builder.Connect(scene.scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor


def read_frame(sensor: RgbdSensor, sensor_context: Context, config: CameraConfig) -> RgbdFrame:
    """Renders the sensor's images in ``sensor_context`` and returns them as an RgbdFrame."""
    color = sensor.color_image_output_port().Eval(sensor_context).data[:, :, :3].copy()
    depth = sensor.depth_image_32F_output_port().Eval(sensor_context).data[:, :, 0].copy()
    label = sensor.label_image_output_port().Eval(sensor_context).data[:, :, 0].copy()
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float32)
    X_WC = sensor.body_pose_in_world_output_port().Eval(sensor_context)
    return RgbdFrame(color, depth, intrinsics_matrix(config), X_WC, label.astype(np.int32))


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


def check_camera_sees_table(scene) -> None:
    """Raises ``SceneError`` when no pixel of the head camera's image hits the table top."""
    from drake_hiergrasp.scene.objects import SceneError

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
