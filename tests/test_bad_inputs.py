"""The bad inputs of issue 16, one by one: each is refused with the project's error type,
naming the file and the field, and the command prints one line and exits 2."""

import json
import pickle
import shutil
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import samples

from drake_hiergrasp.cli import main
from drake_hiergrasp.dataset.store import GraspDataset, seal_dataset
from drake_hiergrasp.errors import (
    DatasetError,
    FrameError,
    HiergraspError,
    InputFileError,
    ModelFileError,
    SceneError,
    WeightsError,
)
from drake_hiergrasp.features.model_io import load_model
from drake_hiergrasp.sensing.files import load_frame, read_depth, read_intrinsics, read_pose


def test_old_names_are_the_projects_error_types():
    from drake_hiergrasp.dataset.store import DatasetError as D
    from drake_hiergrasp.errors import LearningError
    from drake_hiergrasp.features.model_io import ModelFileError as M
    from drake_hiergrasp.perception.backbones import BackboneError
    from drake_hiergrasp.scene.objects import SceneError as S
    from drake_hiergrasp.sensing.rgbd import FrameError as F

    for e in (D, M, S, F, LearningError, BackboneError, WeightsError):
        assert issubclass(e, HiergraspError) and issubclass(e, ValueError)
    assert issubclass(D, InputFileError) and issubclass(WeightsError, BackboneError)


# ---- dataset ---------------------------------------------------------------------------


@pytest.fixture
def dataset(tmp_path):
    return samples.write_dataset(tmp_path / "ds.h5")


def _edit(path: Path, fn) -> Path:
    with h5py.File(path, "a") as f:
        fn(f)
    seal_dataset(path)
    return path


def _refused(path, *needles):
    with pytest.raises(DatasetError) as e:
        with GraspDataset.open(path) as ds:
            for i in range(len(ds)):
                ds[i]
    msg = str(e.value)
    assert str(path) in msg
    for n in needles:
        assert n in msg, msg
    return msg


def test_dataset_round_trip_of_the_sample(dataset):
    with GraspDataset.open(dataset) as ds:
        assert len(ds) == 3 and ds[2].split == "novel" and ds.hand_frames == samples.HAND_FRAMES


def test_corrupt_dataset_bytes_are_caught_before_h5py(dataset):
    data = bytearray(dataset.read_bytes())
    data[len(data) // 2] ^= 0xFF
    dataset.write_bytes(bytes(data))
    _refused(dataset, "checksum does not match", "rebuild")


def test_truncated_and_extended_datasets(dataset, tmp_path):
    cut = tmp_path / "cut.h5"
    cut.write_bytes(dataset.read_bytes()[:5000])
    _refused(cut, "truncated")
    longer = tmp_path / "long.h5"
    longer.write_bytes(dataset.read_bytes() + b"\0")
    _refused(longer, "bytes more")


def test_unsealed_schema_1_dataset_is_refused_with_advice(dataset, tmp_path):
    old = tmp_path / "old.h5"
    with h5py.File(old, "w") as f:
        f.attrs["schema_version"] = 1
    _refused(old, "unsealed", "hiergrasp dataset build")


def test_dataset_folder_and_empty_file(tmp_path):
    _refused(tmp_path, "folder")
    empty = tmp_path / "empty.h5"
    empty.write_bytes(b"")
    _refused(empty, "empty")


def test_dataset_field_replaced_by_a_group_or_a_scalar(dataset, tmp_path):
    g = _edit(shutil.copy(dataset, tmp_path / "g.h5"), lambda f: (f.pop("K"), f.create_group("K")))
    _refused(g, "'K'", "Group")
    s = _edit(
        shutil.copy(dataset, tmp_path / "s.h5"),
        lambda f: (f.pop("p_CT"), f.create_dataset("p_CT", data=1.0)),
    )
    _refused(s, "'p_CT'", "shape")


def test_dataset_attributes_null_list_or_broken_json(dataset, tmp_path):
    def set_attr(name, value):
        return lambda f: f.attrs.__setitem__(name, value)

    null = _edit(shutil.copy(dataset, tmp_path / "n.h5"), set_attr("hand_frames", "null"))
    _refused(null, "'hand_frames'", "JSON list")
    broken = _edit(shutil.copy(dataset, tmp_path / "b.h5"), set_attr("joint_names", '["j0"'))
    _refused(broken, "'joint_names'", "not valid JSON")
    number = _edit(shutil.copy(dataset, tmp_path / "c.h5"), set_attr("config", 5))
    _refused(number, "'config'", "JSON text")


def test_dataset_non_rigid_pose_and_bad_intrinsics(dataset, tmp_path):
    def shear(f):
        X = f["X_WC"][1]
        X[0, 1] += 0.05
        f["X_WC"][1] = X

    _refused(
        _edit(shutil.copy(dataset, tmp_path / "x.h5"), shear), "record 1", "'X_WC'", "not rigid"
    )

    def nan_t(f):
        X = f["X_CF"][0]
        X[1, 2, 3] = np.nan
        f["X_CF"][0] = X

    _refused(_edit(shutil.copy(dataset, tmp_path / "t.h5"), nan_t), "'X_CF'", "NaN")

    def far_cx(f):
        K = f["K"][2]
        K[0, 2] = -500
        f["K"][2] = K

    _refused(_edit(shutil.copy(dataset, tmp_path / "k.h5"), far_cx), "'K'", "principal point")

    def inf_depth(f):
        d = f["depth"][0]
        d[3, 3] = np.inf
        f["depth"][0] = d

    _refused(_edit(shutil.copy(dataset, tmp_path / "d.h5"), inf_depth), "'depth'")


def test_dataset_wrong_dtype_and_unknown_split(dataset, tmp_path):
    def to_float(f):
        a = f["color"][()]
        del f["color"]
        f.create_dataset("color", data=a.astype(np.float32))

    _refused(_edit(shutil.copy(dataset, tmp_path / "c.h5"), to_float), "'color'", "dtype")

    def split(f):
        f["split"][0] = "train"

    _refused(_edit(shutil.copy(dataset, tmp_path / "s.h5"), split), "'split'", "train")


def test_a_second_build_of_the_same_file_is_refused(tmp_path):
    from drake_hiergrasp.dataset.store import DatasetWriter

    path = tmp_path / "d.h5"
    first = DatasetWriter(path, {}, samples.JOINTS, samples.HAND_FRAMES, (samples.H, samples.W))
    with pytest.raises(DatasetError, match="another build is writing"):
        DatasetWriter(path, {}, samples.JOINTS, samples.HAND_FRAMES, (samples.H, samples.W))
    first.append(samples.record(0))
    first.close()
    with GraspDataset.open(path) as ds:
        assert len(ds) == 1
    assert not (tmp_path / "d.h5.lock").exists() and not (tmp_path / "d.h5.partial").exists()


def test_dataset_inspect_of_a_corrupt_file_is_one_line(dataset, tmp_path, capsys):
    data = bytearray(dataset.read_bytes())
    data[len(data) - 100] ^= 0x10
    dataset.write_bytes(bytes(data))
    assert main(["dataset", "inspect", str(dataset), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "checksum" in err[0]


# ---- model files -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    return samples.write_model(tmp_path_factory.mktemp("model") / "m.npz")


def _model_refused(path, *needles):
    with pytest.raises(ModelFileError) as e:
        load_model(path)
    msg = str(e.value)
    assert str(path) in msg
    for n in needles:
        assert n in msg, msg
    assert "allow_pickle" not in msg
    return msg


def _rewrite_model(src: Path, dst: Path, meta_fn=None, arrays_fn=None) -> Path:
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    if meta_fn:
        meta = meta_fn(meta)
    if arrays_fn:
        arrays_fn(arrays)
    np.savez_compressed(dst, meta=np.array(json.dumps(meta)), **arrays)
    return dst


def test_sample_model_loads(model_file):
    m = load_model(model_file)
    assert m.object_type == "cylinder" and len(m.effectors["thumb_tip"].features) == 4


def test_damaged_deflate_stream_and_random_bytes(model_file, tmp_path):
    data = bytearray(model_file.read_bytes())
    with zipfile.ZipFile(model_file) as zf:
        info = zf.getinfo("thumb_tip/offsets_T.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    data[start + info.compress_size // 2] ^= 0xFF
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(data))
    _model_refused(bad, "retrain")
    noise = tmp_path / "noise.npz"
    noise.write_bytes(np.random.default_rng(0).bytes(3000))
    _model_refused(noise, "not an .npz archive")


def test_zip_version_too_new(model_file, tmp_path):
    data = bytearray(model_file.read_bytes())
    cd = data.rfind(b"PK\x01\x02")  # last central directory entry
    data[cd + 6] = 99  # version needed to extract: 9.9
    bad = tmp_path / "v.npz"
    bad.write_bytes(bytes(data))
    _model_refused(bad)


def test_model_meta_a_list_and_filter_out_of_range(model_file, tmp_path):
    _model_refused(_rewrite_model(model_file, tmp_path / "l.npz", lambda m: [m]), "JSON object")

    def far(m):
        m["effectors"]["thumb_tip"][0] = [600]
        return m

    _model_refused(
        _rewrite_model(model_file, tmp_path / "f.npz", far), "effectors.thumb_tip[0]", "range"
    )


def test_model_unknown_object_type_and_wrong_types(model_file, tmp_path):
    def typ(m):
        m["object_type"] = "sphere"
        return m

    _model_refused(_rewrite_model(model_file, tmp_path / "t.npz", typ), "'object_type'")

    def cfg(m):
        m["config"]["n5"] = "five"
        return m

    _model_refused(_rewrite_model(model_file, tmp_path / "c.npz", cfg), "'config.n5'")


def test_model_offsets_wrong_dtype_nan_and_far(model_file, tmp_path):
    def ints(a):
        a["index_tip/offsets_T"] = np.nan_to_num(a["index_tip/offsets_T"]).astype(np.int64)

    _model_refused(
        _rewrite_model(model_file, tmp_path / "i.npz", arrays_fn=ints), "offsets_T", "floats"
    )

    def nan_var(a):
        a["hand_frame/variance"][1] = np.nan

    _model_refused(
        _rewrite_model(model_file, tmp_path / "n.npz", arrays_fn=nan_var), "variance", "NaN"
    )

    def far(a):
        a["hand_frame/offsets_T"][2, 0, 0] = 3.0

    _model_refused(_rewrite_model(model_file, tmp_path / "o.npz", arrays_fn=far), "longer than")

    def never(a):
        a["thumb_tip/offsets_T"][3] = np.nan

    _model_refused(_rewrite_model(model_file, tmp_path / "v.npz", arrays_fn=never), "never located")

    def sheared(a):
        a["posture/R_GH"] = np.array([[1, 0.1, 0], [0, 1, 0], [0, 0, 1.0]])

    _model_refused(
        _rewrite_model(model_file, tmp_path / "r.npz", arrays_fn=sheared), "R_GH", "rotation"
    )


def test_model_path_is_a_folder(tmp_path):
    _model_refused(tmp_path, "folder")


# ---- frame files -----------------------------------------------------------------------


@pytest.fixture
def frame_files(tmp_path):
    return samples.write_frame_files(tmp_path / "frame")


def _frame_refused(fn, *needles):
    with pytest.raises(FrameError) as e:
        fn()
    msg = str(e.value)
    for n in needles:
        assert n in msg, msg
    return msg


def test_sample_frame_loads(frame_files):
    f = frame_files
    for pose in ("pose_json", "pose_npy", "pose_tf"):
        frame = load_frame(f["color"], f["depth"], intrinsics_path=f["intrinsics"], pose=f[pose])
        np.testing.assert_allclose(frame.X_WC.GetAsMatrix4(), samples.pose(), atol=1e-8)


def test_npy_with_a_corrupt_header(frame_files):
    path = frame_files["depth"]
    data = bytearray(path.read_bytes())
    data[20:30] = b"(((((((((("
    path.write_bytes(bytes(data))
    _frame_refused(lambda: read_depth(path), str(path), "not a valid .npy")


@pytest.mark.parametrize(
    "content, field",
    [
        ([1, 2, 3, 4], "JSON object"),
        ({"fx": [525], "fy": 525, "cx": 10, "cy": 10}, "'fx'"),
        ({"fx": "", "fy": 525, "cx": 10, "cy": 10}, "'fx'"),
        ({"fx": "abc", "fy": 525, "cx": 10, "cy": 10}, "'fx'"),
        ({"fx": -5, "fy": 525, "cx": 10, "cy": 10}, "positive"),
        ({"K": [[1, 0, 0], [0, 1]]}, "'K'"),
        ({"fx": 1, "fy": 1, "cx": 1}, "'cy'"),
    ],
)
def test_intrinsics_of_the_wrong_shape_or_type(tmp_path, content, field):
    path = tmp_path / "intr.json"
    path.write_text(json.dumps(content))
    _frame_refused(lambda: read_intrinsics(path), str(path), field)


def test_broken_intrinsics_json(tmp_path):
    path = tmp_path / "intr.json"
    path.write_text('{"fx": 1,')
    _frame_refused(lambda: read_intrinsics(path), str(path), "not JSON")


def test_principal_point_far_outside_the_image(frame_files, tmp_path):
    path = tmp_path / "intr.json"
    path.write_text(json.dumps({"fx": 30, "fy": 30, "cx": 16, "cy": 900}))
    f = frame_files
    _frame_refused(
        lambda: load_frame(f["color"], f["depth"], intrinsics_path=path),
        str(path),
        "principal point",
    )


def _write_pose(tmp_path, X, suffix=".json"):
    path = tmp_path / f"pose{suffix}"
    if suffix == ".json":
        path.write_text(json.dumps({"X_WC": np.asarray(X).tolist()}))
    else:
        np.save(path, np.asarray(X))
    return path


def test_pose_that_is_not_rigid(tmp_path):
    X = samples.pose()
    X[0, 1] += 0.05  # a shear
    _frame_refused(lambda: read_pose(_write_pose(tmp_path, X)), "not rigid", "tolerance")
    X = samples.pose()
    X[3, 0] = 0.3
    _frame_refused(lambda: read_pose(_write_pose(tmp_path, X, ".npy")), "bottom row")
    X = samples.pose()
    X[1, 3] = np.nan
    path = tmp_path / "nan.json"
    path.write_text(json.dumps({"X_WC": X.tolist()}))  # json writes NaN
    _frame_refused(lambda: read_pose(path), "NaN")
    X = samples.pose()
    X[:3, :3] *= 1.01  # a scale
    _frame_refused(lambda: read_pose(_write_pose(tmp_path, X)), "not rigid")


@pytest.mark.parametrize(
    "content", [[[1, 0], [0, 1]], {"X_WC": [[1, 0, 0, 0]] * 3}, {"X_WC": "eye"}, {"pose": 1}]
)
def test_pose_json_of_the_wrong_shape(tmp_path, content):
    path = tmp_path / "pose.json"
    path.write_text(json.dumps(content))
    _frame_refused(lambda: read_pose(path), str(path), "X_WC")


def test_tf_with_two_numbers(tmp_path):
    path = tmp_path / "pose.tf"
    path.write_text("1.0 2.0\n")
    _frame_refused(lambda: read_pose(path), str(path), "6 lines")


def test_color_that_is_a_folder(frame_files, tmp_path):
    f = frame_files
    _frame_refused(
        lambda: load_frame(tmp_path, f["depth"], intrinsics_path=f["intrinsics"]), "is a folder"
    )


# ---- scenarios, objects, names -----------------------------------------------------------


@pytest.mark.parametrize(
    "text, field",
    [
        ("{plant_config: {contact_model: foo}}", "contact_model"),
        ("{lights: [{type: sun}]}", "lights[0].type"),
        ("{table: {friction: -1}}", "table.friction"),
        ("{objects: [{name: maxwell_can, xy: [.nan, 0.2]}]}", "objects[0].xy"),
        ("{objects: [{name: maxwell_can, xy: [3.0, 0.2]}]}", "off the table"),
        ("{objects: [{name: ../../evil}]}", "objects[0].name"),
        ("{camera: {width: 0}}", "camera.width"),
    ],
)
def test_scenario_values_drake_would_reject(text, field):
    from drake_hiergrasp.scene.scenario import load_scenario

    with pytest.raises(SceneError, match=field.replace("[", r"\[").replace("]", r"\]")):
        load_scenario("default", text=text)


def test_render_with_a_rejected_scenario_value_is_one_line(tmp_path, capsys):
    args = ["render", "--set", "{plant_config: {contact_model: foo}}", "--out", str(tmp_path / "r")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "contact_model" in err[0]


def test_object_names_never_become_paths_outside_the_cache(tmp_path, monkeypatch):
    from drake_hiergrasp.scene import textures
    from drake_hiergrasp.scene.objects import load_object_set

    monkeypatch.setenv("DRAKE_HIERGRASP_CACHE", str(tmp_path / "cache"))
    victim = tmp_path / "precious.obj"
    victim.write_text("mine")
    for name in ("../../../precious", "a/b", "..", "", "x\\y"):
        with pytest.raises(SceneError, match="not allowed|non-empty"):
            textures.textured_box_obj(name, 0, (0.1, 0.1, 0.1))
    assert victim.read_text() == "mine"
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects:\n  - {name: ../evil, shape: cuboid, size: [0.1, 0.1, 0.1]}\n")
    with pytest.raises(SceneError, match="name"):
        load_object_set(str(bad))


# ---- weights ----------------------------------------------------------------------------


def test_weights_with_nan_and_random_bytes(tmp_path):
    from drake_hiergrasp.perception.backbones import (
        SqueezeNet11,
        load_numpy_pickle,
        squeezenet_weights_path,
    )

    w = load_numpy_pickle(squeezenet_weights_path())
    kernel, bias = w["fire8/expand3x3"]
    kernel = kernel.copy()
    kernel[0, 0, 0, 0] = np.nan
    w["fire8/expand3x3"] = [kernel, bias]
    path = tmp_path / "nan.pkl"
    path.write_bytes(pickle.dumps(w))  # a test fixture in the weights' own format
    with pytest.raises(WeightsError, match="fire8/expand3x3"):
        SqueezeNet11(weights=path)
    noise = tmp_path / "noise.pkl"
    noise.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(WeightsError, match="damaged"):
        load_numpy_pickle(noise)


# ---- the command line -------------------------------------------------------------------


def _one_line(capsys) -> str:
    cap = capsys.readouterr()
    lines = (cap.out + cap.err).strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in lines[0], lines
    return lines[0]


def test_out_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["render", "--out", str(f), "--no-meshcat"]) == 2
    assert "is a file" in _one_line(capsys)


@pytest.mark.parametrize(
    "xy, needle", [(("nan", "0.2"), "not a finite number"), (("1.9", "0.2"), "off the table")]
)
def test_trial_with_nan_or_off_table_xy(model_file, tmp_path, capsys, xy, needle):
    args = ["trial", "--model", str(model_file), "--xy", *xy, "--out", str(tmp_path / "t")]
    assert main(args) == 2
    assert needle in _one_line(capsys)
    assert not (tmp_path / "t").exists()


def test_train_with_a_typo_in_exclude_or_locate_at(dataset, tmp_path, capsys):
    base = ["train", "--dataset", str(dataset), "--type", "cylinder", "--out", str(tmp_path / "m")]
    assert main(base + ["--exclude", "maxwel_can"]) == 2
    line = _one_line(capsys)
    assert "maxwel_can" in line and "maxwell_can" in line
    assert main(base + ["--locate-at", "fire99"]) == 2
    line = _one_line(capsys)
    assert "fire99" in line and "fire3" in line


def test_predict_with_nan_focal_length(frame_files, model_file, capsys):
    f = frame_files
    args = ["predict", "--model", str(model_file), "--color", str(f["color"])]
    args += ["--depth", str(f["depth"]), "--fx", "nan", "--fy", "1", "--cx", "1", "--cy", "1"]
    assert main(args) == 2
    assert "finite" in _one_line(capsys)


def _as_schema_1(sealed: Path, old: Path) -> Path:
    """The file an older drake_hiergrasp wrote: no user block, schema version 1."""
    with h5py.File(sealed, "r") as f, h5py.File(old, "w") as g:
        for name in f:
            f.copy(f[name], g, name=name)
        for k, v in f.attrs.items():
            g.attrs[k] = v
        g.attrs["schema_version"] = 1
    return old


def test_upgrade_seals_a_schema_1_dataset(dataset, tmp_path, capsys):
    old = _as_schema_1(dataset, tmp_path / "old.h5")
    _refused(old, "unsealed", "hiergrasp dataset upgrade")
    assert main(["dataset", "upgrade", str(old)]) == 0
    assert "schema 2" in capsys.readouterr().out
    with GraspDataset.open(old) as a, GraspDataset.open(dataset) as b:
        assert len(a) == len(b)
        np.testing.assert_array_equal(a[1].frame.depth, b[1].frame.depth)
    assert main(["dataset", "upgrade", str(old)]) == 2  # sealed now: nothing to upgrade
    assert "nothing to upgrade" in _one_line(capsys)


def test_overflowing_values_are_refused_not_accepted(tmp_path):
    from drake_hiergrasp.errors import check_rigid

    X = np.eye(4)
    X[0, :3] = [1e200, -1e200, 1e200]  # R^T R overflows to inf - inf = NaN
    with pytest.raises(InputFileError, match="not rigid"):
        check_rigid(X, "pose")
    path = tmp_path / "intr.json"
    path.write_text('{"fx": 30, "fy": 30, "cx": 1000000000000000000000000000000000, "cy": 2}')
    with pytest.raises(FrameError, match="principal point|'cx'"):
        load_frame(*_tiny_frame(tmp_path), intrinsics_path=path)
    path.write_text('{"fx": 1e999, "fy": 30, "cx": 3, "cy": 2}')  # json reads inf
    with pytest.raises(FrameError, match="'fx'"):
        read_intrinsics(path)


def _tiny_frame(tmp_path):
    f = samples.write_frame_files(tmp_path / "tiny")
    return f["color"], f["depth"]


def test_ctrl_c_is_one_line_and_exit_130(dataset, tmp_path, capsys, monkeypatch):
    import drake_hiergrasp.dataset.inspect as inspect_module

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(inspect_module, "inspect", interrupted)
    assert main(["dataset", "inspect", str(dataset), "--out", str(tmp_path / "o")]) == 130
    assert "aborted" in capsys.readouterr().err


def test_dataset_build_into_a_folder(tmp_path, capsys):
    assert main(["dataset", "build", "--small", "--out", str(tmp_path)]) == 2
    assert "is a folder" in _one_line(capsys)


def test_a_spinning_read_is_cut_off_by_the_open_guard(dataset, monkeypatch):
    import time

    from drake_hiergrasp.dataset import store

    def spin(path):  # what h5py does on some damaged files
        time.sleep(60)
        return ""

    monkeypatch.setattr(store, "_check_in_child", spin)
    monkeypatch.setattr(store.GraspDataset, "OPEN_TIMEOUT_S", 1.0)
    t0 = time.perf_counter()
    with pytest.raises(DatasetError, match="did not finish in 1 s"):
        GraspDataset.open(dataset)
    assert time.perf_counter() - t0 < 10
