"""A meshcat recording opened in a real headless browser (Debian's chromium), offline: the
page opens framed on R2 and the table, draws the robot and throws no page errors."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

WIDTH, HEIGHT = 1200, 800
MESHCAT_FOV_Y_DEG = 75.0
"""The vertical field of view of meshcat's default perspective camera."""


def _chromium() -> str:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    if os.environ.get("CI"):
        pytest.fail("chromium is not installed: scripts/setup.sh installs it (Debian 'chromium')")
    pytest.skip("chromium is not installed (scripts/setup.sh installs it; in CI this test runs)")


def _record_scene(path):
    """A two-frame meshcat recording of the default scene, written as the trials write
    theirs (``add_meshcat`` frames the camera, ``save_recording`` writes the page)."""
    from pydrake.geometry import Meshcat

    from drake_hiergrasp.scene.build import build_scene
    from drake_hiergrasp.scene.scenario import load_scenario
    from drake_hiergrasp.visualization import add_meshcat, save_recording

    scene = build_scene(load_scenario("default"))
    meshcat = Meshcat()
    add_meshcat(scene.builder, scene, meshcat)
    diagram = scene.builder.Build()
    context = diagram.CreateDefaultContext()
    meshcat.StartRecording(set_visualizations_while_recording=False)
    for t in (0.0, 0.1):
        context.SetTime(t)
        diagram.ForcedPublish(context)
    save_recording(meshcat, path)
    return scene


def _pixel(p_W, camera, target) -> tuple[int, int]:
    """Where meshcat's camera at ``camera`` looking at ``target`` (z up) draws ``p_W``."""
    forward = (target - camera) / np.linalg.norm(target - camera)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    d = np.asarray(p_W) - camera
    f = (HEIGHT / 2) / np.tan(np.radians(MESHCAT_FOV_Y_DEG / 2))
    z = d @ forward
    return int(WIDTH / 2 + f * (d @ right) / z), int(HEIGHT / 2 - f * (d @ up) / z)


def test_recording_opens_framed_on_the_robot(tmp_path):
    import cv2

    from drake_hiergrasp.scene.build import camera_pose_in_world
    from drake_hiergrasp.visualization import robot_and_table_view

    browser = _chromium()
    html = tmp_path / "recording.html"
    scene = _record_scene(html)
    shot = tmp_path / "shot.png"
    profile = tmp_path / "profile"
    profile.mkdir()
    run = subprocess.run(
        [
            browser,
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--use-gl=swiftshader",
            "--enable-unsafe-swiftshader",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            f"--user-data-dir={profile}",
            "--enable-logging=stderr",
            "--v=0",
            f"--window-size={WIDTH},{HEIGHT}",
            "--virtual-time-budget=15000",
            f"--screenshot={shot}",
            html.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    log = run.stdout + run.stderr
    assert run.returncode == 0 and shot.exists(), log[-3000:]
    errors = [line for line in log.splitlines() if "Uncaught" in line]
    assert not errors, "page errors:\n" + "\n".join(errors)

    image = cv2.imread(str(shot))
    assert image is not None and image.shape[:2] == (HEIGHT, WIDTH), "no screenshot"
    assert image.std() > 10, "the screenshot is blank"
    # Drawn: unlike meshcat's background, a grey gradient (its colour in the top corners,
    # where nothing is drawn), in brightness or in colour (the yellow head, the wood table).
    corners = np.concatenate([image[:40, :40].reshape(-1, 3), image[:40, -40:].reshape(-1, 3)])
    background = np.median(corners, axis=0)
    saturation = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)[..., 1]
    drawn = (np.abs(image.astype(float) - background).max(axis=2) > 40) | (saturation > 35)

    camera, target = robot_and_table_view(scene.scenario.table.center_xy, scene.table_top_z)
    head = camera_pose_in_world(scene.scenario.r2).translation()  # R2's head camera
    u, v = _pixel(head, camera, target)
    assert 100 < u < WIDTH - 100 and 100 < v < HEIGHT - 100, "the robot is out of the view"
    around_head = drawn[v - 30 : v + 30, u - 30 : u + 30]
    assert around_head.mean() > 0.5, (
        f"the robot's head is not drawn where it should be (pixel {u}, {v}): "
        f"{around_head.mean():.0%} of the pixels around it differ from the background"
    )
    u, v = _pixel([*scene.scenario.table.center_xy, scene.table_top_z], camera, target)
    assert drawn[v - 20 : v + 20, u - 20 : u + 20].mean() > 0.5, "the table is not drawn"
    # Framed: the robot and the table fill a good part of the page, not a speck far away.
    assert drawn.mean() > 0.1, f"only {drawn.mean():.0%} of the page shows anything"
