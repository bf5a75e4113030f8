"""Saving and loading trained models: one ``.npz`` of arrays plus JSON metadata, no pickle.

``np.load(..., allow_pickle=False)`` refuses object arrays, so a model file can carry
numbers and text only. The metadata names the format version, the backbone and its layer
roles, the method, the object type and every parameter; loading a model with another
backbone, another format version or a damaged file fails with a ``ModelFileError``.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path

import numpy as np

from drake_hiergrasp import __version__
from drake_hiergrasp.errors import ModelFileError
from drake_hiergrasp.features.learning import (
    EFFECTORS,
    EffectorModel,
    FeatureConfig,
    GraspModel,
    HandPosture,
)
from drake_hiergrasp.perception.masked_cnn import CropConfig, PerceptionConfig
from drake_hiergrasp.perception.segmentation import SegmentationConfig

MODEL_FORMAT = "drake_hiergrasp.grasp_model"
MODEL_VERSION = 1


def save_model(model: GraspModel, path: str | Path, overwrite: bool = False) -> Path:
    """Writes ``model`` to ``path`` (.npz). Refuses to replace a file unless ``overwrite``."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    if path.exists() and not overwrite:
        raise FileExistsError(
            f"model file {path} exists; choose another name or pass --force to replace it"
        )
    meta = {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        "package_version": __version__,
        "method": model.method,
        "object_type": model.object_type,
        "backbone": model.backbone,
        "roles": list(model.roles),
        "config": dataclasses.asdict(model.config),
        "conv5": model.conv5,
        "tree": model.tree,
        "training_records": model.training_records,
        "perception": dataclasses.asdict(model.perception),
        "effectors": {
            e: [list(map(int, f)) for f in em.features] for e, em in model.effectors.items()
        },
    }
    arrays = {"meta": np.array(json.dumps(meta))}
    for e, em in model.effectors.items():
        arrays[f"{e}/offsets_T"] = em.offsets_T.astype(np.float64)
        arrays[f"{e}/variance"] = em.variance.astype(np.float64)
    if model.posture is not None:
        arrays["posture/R_GH"] = np.asarray(model.posture.R_GH, np.float64)
        arrays["posture/q_hand"] = np.asarray(model.posture.q_hand, np.float64)
        if model.posture.p_GH is not None:
            arrays["posture/p_GH"] = np.asarray(model.posture.p_GH, np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)
    return path


def load_model(path: str | Path, backbone: str | None = None) -> GraspModel:
    """Reads a model; with ``backbone`` given, refuses one trained with another backbone."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"no model file {path}; train one with 'hiergrasp train'")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in z.files if k != "meta"}
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, KeyError) as e:
        raise ModelFileError(
            f"{path} is not a readable model file ({type(e).__name__}: "
            f"{e}); it may be truncated: retrain it"
        ) from None
    if meta.get("format") != MODEL_FORMAT:
        raise ModelFileError(f"{path} is not a drake_hiergrasp grasp model")
    if meta.get("version") != MODEL_VERSION:
        raise ModelFileError(
            f"{path} has model format version {meta.get('version')}, this "
            f"drake_hiergrasp reads version {MODEL_VERSION}; retrain it"
        )
    if backbone is not None and meta["backbone"] != backbone:
        raise ModelFileError(
            f"{path} was trained with backbone '{meta['backbone']}', not "
            f"'{backbone}'; use that backbone or retrain the model"
        )
    try:
        effectors = {}
        for e in EFFECTORS:
            feats = [tuple(f) for f in meta["effectors"][e]]
            offs = arrays[f"{e}/offsets_T"]
            var = arrays[f"{e}/variance"]
            if offs.shape[:1] != (len(feats),) or var.shape != (len(feats),):
                raise ModelFileError(f"{path}: the {e} arrays do not match its features")
            effectors[e] = EffectorModel(feats, offs, var)
        posture = None
        if "posture/R_GH" in arrays:
            R_GH, q_hand = arrays["posture/R_GH"], arrays["posture/q_hand"]
            if R_GH.shape != (3, 3) or q_hand.ndim != 1:
                raise ModelFileError(f"{path}: the hand posture arrays are malformed")
            p_GH = arrays.get("posture/p_GH")
            if p_GH is not None and p_GH.shape != (3,):
                raise ModelFileError(f"{path}: the hand posture arrays are malformed")
            posture = HandPosture(R_GH, q_hand, p_GH)
        pc = meta["perception"]
        perception = PerceptionConfig(
            segmentation=SegmentationConfig(**pc["segmentation"]), crop=CropConfig(**pc["crop"])
        )
        return GraspModel(
            method=meta["method"],
            object_type=meta["object_type"],
            backbone=meta["backbone"],
            roles=tuple(meta["roles"]),
            config=FeatureConfig(**meta["config"]),
            conv5=list(meta["conv5"]),
            tree={k: list(v) for k, v in meta["tree"].items()},
            effectors=effectors,
            training_records=list(meta["training_records"]),
            perception=perception,
            posture=posture,
        )
    except ModelFileError:
        raise
    except (KeyError, TypeError) as e:
        raise ModelFileError(f"{path} lacks or garbles the field {e}; retrain it") from None
