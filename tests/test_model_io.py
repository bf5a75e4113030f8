"""Model files (``features.model_io``): a round trip, and the errors of bad files."""

import numpy as np
import pytest

from drake_hiergrasp.features.model import EFFECTORS
from drake_hiergrasp.features.model_io import ModelFileError, load_model, save_model
from drake_hiergrasp.features.prediction import predict


def test_model_file_round_trip_and_errors(tmp_path, cylinder_model, squeezenet, records):
    path = save_model(cylinder_model, tmp_path / "cyl.npz")
    back = load_model(path, backbone="squeezenet1_1")
    np.testing.assert_array_equal(back.posture.p_GH, cylinder_model.posture.p_GH)
    frame = records["cylinder"][1].frame
    a, b = predict(cylinder_model, squeezenet, frame), predict(back, squeezenet, frame)
    for e in EFFECTORS:
        np.testing.assert_array_equal(a.points_C[e], b.points_C[e])
    with pytest.raises(FileExistsError):
        save_model(cylinder_model, path)
    with pytest.raises(ModelFileError, match="backbone 'squeezenet1_1', not 'vgg19'"):
        load_model(path, backbone="vgg19")
    cut = tmp_path / "cut.npz"
    cut.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ModelFileError, match="not a readable model file"):
        load_model(cut)
    with pytest.raises(ModelFileError, match="no model file"):
        load_model(tmp_path / "none.npz")


def test_a_model_saved_before_the_scene_scale_keeps_its_input_size(tmp_path, cylinder_model):
    """A file without ``perception.crop.scene_scale`` was learned with every input at
    ``crop.size``: it loads with the scene scale off, a new file with its own."""
    import json

    path = save_model(cylinder_model, tmp_path / "cyl.npz")
    assert (
        load_model(path).perception.crop.scene_scale == cylinder_model.perception.crop.scene_scale
    )
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    del meta["perception"]["crop"]["scene_scale"]
    arrays["meta"] = np.array(json.dumps(meta))
    old = tmp_path / "old.npz"
    np.savez_compressed(old, **arrays)
    assert load_model(old).perception.crop.scene_scale == 1.0
