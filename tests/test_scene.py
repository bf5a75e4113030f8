"""The table-top scene: rendering, depth, point cloud, and clear errors for bad scenes."""

import numpy as np
import open3d as o3d
import pytest

from drake_hiergrasp.errors import FrameError
from drake_hiergrasp.scene.build import build_scene
from drake_hiergrasp.scene.objects import SceneError, load_object_set
from drake_hiergrasp.scene.scenario import PlacedObject, load_scenario
from drake_hiergrasp.sensing.frame import RgbdFrame, point_cloud


def test_object_sets_load_with_paper_names():
    training = load_object_set("training")
    assert sorted(n for n, s in training.items() if s.grasp_type == "cylinder") == sorted(
        ["cetaphil_jar", "wood_cylinder", "maxwell_can", "blue_jar", "paper_roll", "yellow_jar"]
    )
    assert sorted(n for n, s in training.items() if s.grasp_type == "cuboid") == sorted(
        ["cube_box", "redtea_box", "bandage_box", "twinings_box", "brillo_box", "tazo_box"]
    )
    novel = load_object_set("novel")
    assert len(novel) == 10 and not set(novel) & set(training)
    assert all(s.grasp_type == "distractor" for s in load_object_set("distractors").values())


def _table_plane_depth(frame: RgbdFrame, top_z: float) -> np.ndarray:
    """Depth (along the optical axis) at which each pixel's ray meets the table plane."""
    h, w = frame.depth.shape
    K = frame.K
    cols, rows = np.meshgrid(np.arange(w), np.arange(h))
    rays_C = np.stack(
        [(cols - K[0, 2]) / K[0, 0], (rows - K[1, 2]) / K[1, 1], np.ones_like(cols, float)], axis=-1
    )
    R = frame.X_WC.rotation().matrix()
    dz = rays_C @ R[2]  # world z component of each ray (per unit optical depth)
    return (top_z - frame.X_WC.translation()[2]) / dz


def test_depth_sees_the_table_where_the_geometry_is(default_views, default_scenario):
    frame = default_views.head
    top_z = build_scene(default_scenario).table_top_z
    expected = _table_plane_depth(frame, top_z)
    table = frame.label == 0  # the table is registered on the world body
    assert table.mean() > 0.3
    err = np.abs(frame.depth[table] - expected[table])
    assert np.nanmax(err) < 0.01
    # At the image centre the optical axis meets the table about 0.70 / sin(55 deg) away.
    assert frame.depth[240, 320] == pytest.approx(0.70 / np.sin(np.radians(55)), abs=0.01)


def test_object_is_visible_in_color_and_depth(default_views, default_scenario):
    frame = default_views.head
    scene = build_scene(default_scenario)
    body = scene.object_bodies["redtea_box"]
    mask = frame.label == int(body.index())
    assert mask.sum() > 2000, "the cuboid covers too few pixels"
    expected_table = _table_plane_depth(frame, scene.table_top_z)
    # The box stands on the table: every one of its pixels is nearer than the table plane.
    assert (frame.depth[mask] < expected_table[mask] - 0.005).mean() > 0.95
    table = frame.label == 0
    color_gap = np.abs(frame.color[mask].mean(0) - frame.color[table].mean(0)).max()
    assert color_gap > 30, "the box is not distinguishable from the table in color"
    # Its label is textured: not a flat colour.
    assert frame.color[mask].std(0).max() > 25


def test_point_cloud_table_plane_is_horizontal(default_views):
    frame = default_views.head
    p_W, pixels = point_cloud(frame.depth, frame.K, frame.X_WC, stride=2)
    assert len(p_W) > 20000 and pixels.shape == (len(p_W), 2)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p_W))
    o3d.utility.random.seed(0)
    (a, b, c, _), inliers = cloud.segment_plane(0.005, 3, 200)
    normal = np.array([a, b, c]) / np.linalg.norm([a, b, c])
    assert abs(normal[2]) > np.cos(np.radians(1.0))
    assert len(inliers) > 0.7 * len(p_W)


def test_point_cloud_back_projects_exactly():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    depth = np.full((480, 640), np.nan, np.float32)
    depth[240, 320] = 1.0
    depth[240, 420] = 2.0
    p, px = point_cloud(depth, K)
    np.testing.assert_allclose(p, [[0, 0, 1.0], [0.4, 0, 2.0]], atol=1e-6)
    assert px.tolist() == [[240, 320], [240, 420]]


def test_render_time_is_reported(default_views):
    assert 0 < default_views.render_seconds < 5


def test_frames_validate_sizes_and_dtypes(default_views):
    f = default_views.head
    with pytest.raises(FrameError, match="differ in size"):
        RgbdFrame(f.color, f.depth[:-1], f.K, f.X_WC)
    with pytest.raises(FrameError, match="uint8"):
        RgbdFrame(f.color.astype(np.float32), f.depth, f.K, f.X_WC)
    with pytest.raises(FrameError, match="depth scale"):
        RgbdFrame(f.color, (np.nan_to_num(f.depth) * 1000).astype(np.uint16), f.K, f.X_WC)


# --- Bad scenes: clear errors naming the field. ------------------------------------------


def test_malformed_scenario_yaml_names_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects:\n  - {name: redtea_box, xy: [0.6, 0.2], colour: red}\n")
    with pytest.raises(SceneError, match=r"bad.yaml.*colour"):
        load_scenario(bad)
    bad.write_text("objects: [\n")
    with pytest.raises(SceneError, match="bad.yaml"):
        load_scenario(bad)
    with pytest.raises(SceneError, match="no file"):
        load_scenario(tmp_path / "missing.yaml")


def test_malformed_object_set_names_the_field(tmp_path):
    path = tmp_path / "objs.yaml"
    path.write_text("objects:\n  - {name: thing, shape: cone, size: [0.1, 0.1]}\n")
    with pytest.raises(SceneError, match="shape 'cone' is unknown"):
        load_object_set(str(path))
    path.write_text("objects:\n  - {name: thing, shape: cuboid, size: [0.1, 0.1]}\n")
    with pytest.raises(SceneError, match="needs size with 3 numbers"):
        load_object_set(str(path))
    path.write_text("objects:\n  - {name: thing, shape: cylinder, size: [0.1, 0.1], mass: -1}\n")
    with pytest.raises(SceneError, match="mass"):
        load_object_set(str(path))


def test_unknown_object_name(default_scenario):
    s = load_scenario("default")
    s.objects = [PlacedObject(name="flying_teapot")]
    with pytest.raises(SceneError, match="flying_teapot.*no object of that name"):
        build_scene(s)


def test_object_off_the_table():
    s = load_scenario("default")
    s.objects = [PlacedObject(name="redtea_box", xy=[1.20, 0.2])]
    with pytest.raises(SceneError, match="off the table"):
        build_scene(s)


def test_objects_intersecting():
    s = load_scenario("default")
    s.objects = [
        PlacedObject(name="redtea_box", xy=[0.60, 0.20]),
        PlacedObject(name="maxwell_can", xy=[0.62, 0.25]),
    ]
    with pytest.raises(SceneError, match="'redtea_box' and 'maxwell_can' intersect"):
        build_scene(s)
    s.objects[1].xy = [0.60, 0.34]  # 14 cm apart: fine
    assert len(build_scene(s).object_bodies) == 2


def test_camera_that_sees_no_table():
    # Head level: the image's lowest row looks 26 deg down and meets the table plane 1.4 m
    # ahead, beyond the table's far edge.
    s = load_scenario("default", text="{r2: {neck_deg: [0.0, 0.0, 0.0]}}")
    with pytest.raises(SceneError, match="sees no table"):
        build_scene(s)


def test_cuboid_upright_on_other_faces():
    s = load_scenario("default")
    s.objects = [PlacedObject(name="bandage_box", xy=[0.6, 0.2], upright="+x")]
    scene = build_scene(s)
    X = scene.X_WO_initial["bandage_box"]
    # Lying on a side face: its 4.5 cm depth is now vertical.
    assert X.translation()[2] - scene.table_top_z == pytest.approx(0.045 / 2)
    s.objects[0].upright = "sideways"
    with pytest.raises(SceneError, match="upright"):
        build_scene(s)


def test_generated_test_objects_are_the_seeds_and_in_the_hands_range():
    from drake_hiergrasp.dataset.generate import DatasetConfig, plan_jobs
    from drake_hiergrasp.scene import generated as g

    # The committed set is exactly what its seed draws (nobody picked or edited objects).
    specs = g.generated_objects(g.GENERATED_TEST_SEED)
    assert g.GENERATED_TEST_SET.read_text() == g.object_set_text(specs, g.GENERATED_TEST_SEED)
    loaded = load_object_set("generated_test")
    assert len(loaded) == 20
    kinds = [s.grasp_type for s in loaded.values()]
    assert kinds.count("cylinder") == 10 and kinds.count("cuboid") == 10
    # New objects: no name, size or texture seed shared with the training and novel sets.
    others = load_object_set("training") | load_object_set("novel")
    assert not set(loaded) & set(others)
    assert not {s.texture.seed for s in loaded.values()} & {s.texture.seed for s in others.values()}
    for s in loaded.values():
        if s.shape == "cylinder":
            assert g.CYLINDER_DIAMETER[0] <= s.size[0] <= g.CYLINDER_DIAMETER[1] + 1e-3
            assert g.CYLINDER_HEIGHT[0] <= s.size[1] <= g.CYLINDER_HEIGHT[1] + 1e-3
        else:
            for v, r in zip(s.size, (g.BOX_THIN, g.BOX_WIDTH, g.BOX_HEIGHT)):
                assert r[0] <= v <= r[1] + 1e-3
    # Another seed draws other objects; the dataset generator takes the set for its novel split.
    assert [s.size for s in g.generated_objects(1)] != [s.size for s in specs]
    jobs = plan_jobs(
        DatasetConfig(
            records_per_object=0, clutter_per_type=0, novel_per_object=2, novel_set="generated_test"
        )
    )
    assert len(jobs) == 40 and {j.target for j in jobs} == set(loaded)
