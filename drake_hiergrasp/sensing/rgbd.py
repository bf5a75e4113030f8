"""The RGB-D sensor: Drake's ``RgbdSensor`` on R2's head camera, read as ``RgbdFrame``s.

The frame type and point clouds live in ``sensing.frame`` (no Drake systems needed), the
camera's intrinsics and the sees-the-table check in ``scene.camera``; both are re-exported
here for the code that imported them from this module.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Context, DiagramBuilder
from pydrake.systems.sensors import CameraConfig, RgbdSensor

from drake_hiergrasp.errors import FrameError
from drake_hiergrasp.robot.r2 import CAMERA_FRAME
from drake_hiergrasp.scene.camera import check_camera_sees_table, intrinsics_matrix
from drake_hiergrasp.sensing.frame import RgbdFrame, point_cloud, validate_frame

__all__ = [
    "FrameError",
    "RgbdFrame",
    "add_fixed_camera",
    "add_rgbd_sensor",
    "check_camera_sees_table",
    "intrinsics_matrix",
    "point_cloud",
    "read_frame",
    "validate_frame",
]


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
