"""Rendering a scenario: the head camera's color and depth, an external overview, meshcat."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraConfig

from drake_hiergrasp import visualization as vis
from drake_hiergrasp.scene.build import build_scene
from drake_hiergrasp.scene.scenario import Scenario
from drake_hiergrasp.sensing.frame import RgbdFrame
from drake_hiergrasp.sensing.rgbd import add_fixed_camera, add_rgbd_sensor, read_frame


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> RigidTransform:
    """X_WC of an optical frame (z forward, x right, y down) at ``eye`` looking at ``target``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.stack([x, y, z], axis=1)), eye)


OVERVIEW_CAMERA = CameraConfig(
    width=960,
    height=720,
    focal=CameraConfig.FovDegrees(y=45.0),
    renderer_name="vtk",
    name="overview",
)


@dataclass
class SceneViews:
    """What ``render_scenario`` produces."""

    head: RgbdFrame
    overview: np.ndarray
    render_seconds: float
    """Wall time of one color + depth render of the head camera (after a warm-up render)."""
    files: dict[str, Path]


def render_scenario(
    scenario: Scenario, out_dir: Path | None = None, meshcat: bool = True
) -> SceneViews:
    """Builds the scene, renders the head camera and an overview, optionally writes files.

    Files (when ``out_dir`` is given): ``head_color.png``, ``head_depth.png`` (colour-mapped),
    ``head_depth.npy`` (metres, NaN = no return), ``overview.png`` and ``scene.html``
    (standalone meshcat).
    """
    scene = build_scene(scenario)
    builder = scene.builder
    head = add_rgbd_sensor(builder, scene)
    X_WO = look_at(eye=[1.45, -0.85, 1.75], target=[0.35, 0.2, 1.0])
    overview = add_fixed_camera(builder, scene, X_WO, OVERVIEW_CAMERA, "overview")
    viz = vis.add_meshcat(builder, scene) if meshcat else None
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    head_context = head.GetMyContextFromRoot(context)
    read_frame(head, head_context, scenario.camera)  # warm-up: loads meshes and textures
    # A fresh context invalidates the caches, so this second render is a real one.
    context = diagram.CreateDefaultContext()
    head_context = head.GetMyContextFromRoot(context)
    t0 = time.perf_counter()
    frame = read_frame(head, head_context, scenario.camera)
    render_seconds = time.perf_counter() - t0
    overview_rgb = (
        overview.color_image_output_port()
        .Eval(overview.GetMyContextFromRoot(context))
        .data[:, :, :3]
        .copy()
    )

    files: dict[str, Path] = {}
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        files["head_color"] = vis.write_png(out_dir / "head_color.png", frame.color)
        files["head_depth"] = vis.write_png(
            out_dir / "head_depth.png", vis.depth_to_color(frame.depth)
        )
        np.save(out_dir / "head_depth.npy", frame.depth)
        files["head_depth_npy"] = out_dir / "head_depth.npy"
        files["overview"] = vis.write_png(out_dir / "overview.png", overview_rgb)
        if viz is not None:
            diagram.ForcedPublish(context)
            files["meshcat_html"] = vis.save_meshcat_html(viz_meshcat(viz), out_dir / "scene.html")
    return SceneViews(frame, overview_rgb, render_seconds, files)


def viz_meshcat(_viz) -> vis.Meshcat:
    return vis.shared_meshcat()
