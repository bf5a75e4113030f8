"""Training data that looks real: drawn cameras, varied object art, tables, exposure."""

import cv2
import numpy as np
import pytest

from drake_hiergrasp.dataset.realism import (
    AppearanceRanges,
    CameraRanges,
    apply_exposure,
    sample_camera,
)
from drake_hiergrasp.robot.r2 import R2Config
from drake_hiergrasp.scene import appearance, textures
from drake_hiergrasp.scene.build import camera_pose_in_world
from drake_hiergrasp.scene.scenario import default_camera


def test_drawn_cameras_stay_in_their_ranges():
    ranges = CameraRanges()
    base = default_camera()
    X_WH = camera_pose_in_world(R2Config())
    target = np.array([0.58, 0.2, 0.85])
    rng = np.random.default_rng(0)
    tilts, dists = [], []
    for _ in range(200):
        config, X_WC = sample_camera(rng, ranges, base, X_WH, target)
        R = X_WC.rotation().matrix()
        axis, eye = R[:, 2], X_WC.translation()
        tilts.append(np.degrees(np.arcsin(-axis[2])))
        # The aim point is on the optical axis within aim_jitter (x, y) of the target.
        t = (target - eye) @ axis
        assert np.linalg.norm((eye + t * axis - target)[:2]) < 1.5 * ranges.aim_jitter + 0.02
        dists.append(t)
        # Roll: the image x axis stays near the table plane.
        assert abs(np.degrees(np.arcsin(R[2, 0]))) <= ranges.roll_deg + 1e-6
        assert 0.9 * base.focal_x() - 1e-6 <= config.focal_x() <= 1.1 * base.focal_x() + 1e-6
        assert (config.width, config.height) == (640, 480)
        # The sensor is mounted on the head camera frame: parent pose times X_PB is X_WC.
        X = X_WH @ config.X_PB.GetDeterministicValue()
        np.testing.assert_allclose(X.GetAsMatrix4(), X_WC.GetAsMatrix4(), atol=1e-9)
    assert 30 - 1e-6 <= min(tilts) < 35 and 65 < max(tilts) <= 70 + 1e-6
    assert min(dists) > 0.4 and max(dists) < 1.15 and np.ptp(dists) > 0.5


def test_lids_no_longer_share_one_pattern():
    def lid(name, seed, style):
        obj = textures.textured_box_obj(name, seed, (0.1, 0.15, 0.08), style=style)
        atlas = cv2.imread(str(obj.with_suffix(".png")))
        c = textures.CELL
        return atlas[c : 2 * c, c : 2 * c]  # the +z cell

    def structure(img):
        # Which pixels have the lid's most common colour: the layout, whatever the palette.
        flat = img.reshape(-1, 3)
        colours, counts = np.unique(flat, axis=0, return_counts=True)
        return (flat == colours[np.argmax(counts)]).all(axis=1)

    names = [("a_box", 1), ("b_box", 2), ("c_box", 3), ("d_box", 4)]
    old = [structure(lid(n, s, "labels")) for n, s in names]
    assert all((old[0] != o).mean() < 0.02 for o in old[1:])  # the disc and ring, every time
    new = [structure(lid(n, s, "varied")) for n, s in names]
    for i in range(len(new)):
        for j in range(i + 1, len(new)):
            assert (new[i] != new[j]).mean() > 0.1, (i, j, (new[i] != new[j]).mean())
    with pytest.raises(ValueError, match="style"):
        textures.textured_box_obj("e_box", 0, (0.1, 0.1, 0.1), style="plain")


def test_some_faces_are_photographs_and_textures_are_deterministic():
    rng = np.random.default_rng(0)
    pal = [(200, 30, 30), (20, 20, 200), (240, 240, 240)]
    faces = [appearance.varied_face(rng, pal, "BRAND", 128, 128, "top") for _ in range(20)]
    n_colours = [len(np.unique(f.reshape(-1, 3), axis=0)) for f in faces]
    assert max(n_colours) > 2000 and min(n_colours) < 500  # photos and procedural labels
    a = textures.textured_cylinder_obj("f_can", 3, 0.04, 0.1, style="varied")
    b = textures.textured_cylinder_obj("f_can", 3, 0.04, 0.1, style="varied")
    assert a == b
    for name in appearance.FACE_PHOTOS + appearance.TABLE_PHOTOS:
        img = appearance.photo(name)
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3


def test_table_textures():
    assert appearance.table_texture("wood", 0) == textures.wood_texture(0)
    imgs = {k: cv2.imread(str(appearance.table_texture(k, 5))) for k in appearance.TABLE_KINDS}
    for img in imgs.values():
        assert img.shape == (512, 512, 3)
    assert imgs["plain"].std(axis=(0, 1)).max() < 12 < imgs["photo"].std(axis=(0, 1)).max()
    assert appearance.table_texture("photo", 5) == appearance.table_texture("photo", 5)
    with pytest.raises(ValueError, match="unknown"):
        appearance.table_texture("marble", 0)


def test_exposure_jitter():
    rng = np.random.default_rng(0)
    img = np.random.default_rng(1).integers(0, 256, (48, 64, 3)).astype(np.uint8)
    a = apply_exposure(img, np.random.default_rng(3), AppearanceRanges())
    b = apply_exposure(img, np.random.default_rng(3), AppearanceRanges())
    np.testing.assert_array_equal(a, b)
    identity = AppearanceRanges(gain=[1, 1], gamma=[1, 1], white_balance=0, pixel_noise=[0, 0])
    np.testing.assert_array_equal(apply_exposure(img, rng, identity), img)
    dark = AppearanceRanges(gain=[0.5, 0.5], gamma=[1, 1], white_balance=0, pixel_noise=[0, 0])
    assert apply_exposure(img, rng, dark).mean() == pytest.approx(img.mean() / 2, abs=1)


def test_records_with_and_without_realism():
    from drake_hiergrasp.dataset.generate import (
        DatasetConfig,
        DatasetGenerator,
        plan_jobs,
        without_realism,
    )
    from drake_hiergrasp.scene.camera import intrinsics_matrix

    config = DatasetConfig(
        seed=5,
        records_per_object=1,
        clutter_per_type=0,
        novel_per_object=0,
        objects=["brillo_box"],
        novel_objects=["tumbler"],
    )
    job = plan_jobs(config)[0]
    real = DatasetGenerator(config).make_record(job)
    plain = DatasetGenerator(without_realism(config)).make_record(job)
    head = camera_pose_in_world(R2Config())
    np.testing.assert_allclose(plain.frame.X_WC.GetAsMatrix4(), head.GetAsMatrix4(), atol=1e-9)
    np.testing.assert_allclose(plain.frame.K, intrinsics_matrix(default_camera()))
    assert np.isfinite(plain.frame.depth[plain.object_mask()]).all()  # exact depth
    assert not np.allclose(real.frame.X_WC.GetAsMatrix4(), head.GetAsMatrix4(), atol=1e-3)
    assert not np.allclose(real.frame.K, plain.frame.K)
    mask = real.object_mask()
    assert 0 < np.isnan(real.frame.depth[mask]).mean() < 0.5  # faults, but the object is seen
    # The stored depth is the sensor's: on the disparity grid of the record's own focal length.
    z = real.frame.depth[np.isfinite(real.frame.depth)].astype(np.float64)
    noise = DatasetConfig().depth_noise
    steps = real.frame.K[0, 0] * noise.baseline / z / noise.disparity_step_px
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-2)


def test_an_ablated_part_leaves_the_others_alone():
    import dataclasses

    from drake_hiergrasp.dataset.generate import DatasetConfig, DatasetGenerator, plan_jobs

    config = DatasetConfig(
        seed=8,
        records_per_object=1,
        clutter_per_type=0,
        novel_per_object=0,
        objects=["tazo_box"],
        novel_objects=["tumbler"],
        # The table-removal check depends on the depth faults: a scene it rejects is drawn
        # again, which is the one way an ablated part changes the others' draws.
        perceivable_fraction=0.0,
    )
    job = plan_jobs(config)[0]
    full = DatasetGenerator(config).make_record(job)
    no_noise = dataclasses.replace(
        config, depth_noise=dataclasses.replace(config.depth_noise, enabled=False)
    )
    ablated = DatasetGenerator(no_noise).make_record(job)
    np.testing.assert_array_equal(full.frame.color, ablated.frame.color)
    np.testing.assert_array_equal(full.frame.X_WC.GetAsMatrix4(), ablated.frame.X_WC.GetAsMatrix4())
    np.testing.assert_array_equal(full.X_WO.GetAsMatrix4(), ablated.X_WO.GetAsMatrix4())
    assert np.isfinite(ablated.frame.depth[ablated.object_mask()]).all()
    assert not np.array_equal(full.frame.depth, ablated.frame.depth, equal_nan=True)
