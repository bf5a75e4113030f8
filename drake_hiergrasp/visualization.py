"""Pictures people would rather look at: depth colour maps, meshcat scenes as HTML."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
from pydrake.geometry import (
    Meshcat,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Rgba,
    Role,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder

if TYPE_CHECKING:
    from drake_hiergrasp.control.sequencer import GraspTargets
    from drake_hiergrasp.systems import LocatedFeatures


def depth_to_color(
    depth: np.ndarray, near: float | None = None, far: float | None = None
) -> np.ndarray:
    """(H, W) metres → (H, W, 3) uint8 RGB (turbo colour map; no return is black)."""
    valid = np.isfinite(depth) & (depth > 0)
    if not valid.any():
        return np.zeros((*depth.shape, 3), np.uint8)
    near = float(np.min(depth[valid])) if near is None else near
    far = float(np.max(depth[valid])) if far is None else far
    scaled = np.clip((depth - near) / max(far - near, 1e-6), 0, 1)
    img = cv2.applyColorMap(
        (255 * (1 - np.nan_to_num(scaled))).astype(np.uint8), cv2.COLORMAP_TURBO
    )
    img[~valid] = 0
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def write_png(path: Path, rgb: np.ndarray) -> Path:
    """Writes an RGB uint8 image as PNG."""
    path = Path(path)
    if not cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")
    return path


_MESHCAT: Meshcat | None = None


def shared_meshcat() -> Meshcat:
    """One Meshcat server per process (it serves on localhost; port 7000 or the next free)."""
    global _MESHCAT
    if _MESHCAT is None:
        _MESHCAT = Meshcat()
    return _MESHCAT


def add_meshcat(
    builder: DiagramBuilder, scene, meshcat: Meshcat | None = None, role: Role = Role.kIllustration
) -> MeshcatVisualizer:
    """Adds a MeshcatVisualizer of the scene (illustration geometry by default)."""
    meshcat = meshcat or shared_meshcat()
    frame_robot_and_table(meshcat, scene)
    params = MeshcatVisualizerParams(role=role, prefix="scene")
    return MeshcatVisualizer.AddToBuilder(builder, scene.scene_graph, meshcat, params)


def robot_and_table_view(table_center_xy, table_top_z: float) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and target (world frame) of a view from the front left of R2 (its
    left arm's side) that shows the robot, at the origin, and the table in front of it."""
    cx, cy = (float(v) for v in table_center_xy)
    target = np.array([0.5 * cx, 0.5 * cy, table_top_z - 0.1])
    camera = target + np.array([1.25, 1.2, 0.6])
    return camera, target


def frame_robot_and_table(meshcat: Meshcat, scene) -> None:
    """Points meshcat's camera at R2 and its table (``robot_and_table_view``), so that a
    browser, live or opening a saved recording, starts on them rather than far away."""
    camera, target = robot_and_table_view(scene.scenario.table.center_xy, scene.table_top_z)
    meshcat.SetCameraPose(camera, target)


def save_meshcat_html(meshcat: Meshcat, path: Path) -> Path:
    """The meshcat scene (and any published recording) as one standalone HTML file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    return path


def save_recording(meshcat: Meshcat, path: Path) -> Path:
    """Stops meshcat's recording, publishes it as an animation and saves the page
    (``save_meshcat_html``): it opens on the camera that ``add_meshcat`` set."""
    meshcat.StopRecording()
    meshcat.PublishRecording()
    return save_meshcat_html(meshcat, path)


EFFECTOR_COLORS = {
    "hand_frame": Rgba(0.1, 0.4, 1.0, 0.9),
    "thumb_tip": Rgba(1.0, 0.2, 0.1, 0.9),
    "index_tip": Rgba(0.1, 0.8, 0.2, 0.9),
}
"""Colours of the end effectors' targets and features in meshcat."""


def draw_targets(meshcat: Meshcat, targets: GraspTargets, features: LocatedFeatures | None) -> None:
    """Targets as spheres (hand frame blue, thumb red, index green) and, smaller and
    paler, the located features of each end effector."""
    for name, p in (
        ("hand_frame", targets.p_WH),
        ("thumb_tip", targets.p_WT),
        ("index_tip", targets.p_WI),
    ):
        meshcat.SetObject(f"targets/{name}", Sphere(0.012), EFFECTOR_COLORS[name])
        meshcat.SetTransform(f"targets/{name}", RigidTransform(p))
    if features is None or features.error:
        return
    for e, pts in features.positions_W().items():
        c = EFFECTOR_COLORS[e]
        pale = Rgba(c.r(), c.g(), c.b(), 0.45)
        for i, p in enumerate(pts):
            meshcat.SetObject(f"features/{e}/{i}", Sphere(0.006), pale)
            meshcat.SetTransform(f"features/{e}/{i}", RigidTransform(p))
