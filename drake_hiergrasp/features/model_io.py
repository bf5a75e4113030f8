"""Saving and loading trained models: one ``.npz`` of arrays plus JSON metadata, no pickle.

``np.load(..., allow_pickle=False)`` refuses object arrays, so a model file can carry
numbers and text only. The metadata names the format version, the backbone and its layer
roles, the method, the object type and every parameter; loading a model with another
backbone, another format version or a damaged file fails with a ``ModelFileError``.

Loading checks, before numpy parses anything, that the file is a zip archive of the
expected members whose CRC-32s match (a damaged deflate stream, an unknown zip version or
a corrupt ``.npy`` header is a ``ModelFileError``, not a traceback), then every metadata
field's type and range (filter indices against ``STAGE_CHANNELS``) and every array's
dtype, shape and values (offsets finite or NaN = not located, within ``MAX_OFFSET_M``).
"""

from __future__ import annotations

import dataclasses
import json
import tokenize
import zipfile
import zlib
from pathlib import Path

import numpy as np

from drake_hiergrasp import __version__
from drake_hiergrasp.errors import RIGID_TOL, ModelFileError, check_rigid, is_finite_number
from drake_hiergrasp.features.anchoring import AXES as ANCHOR_AXES
from drake_hiergrasp.features.anchoring import (
    HAND_ANCHORS,
    HORIZONTAL_ANCHORS,
    LINE_FRAMES,
    UP_ANCHORS,
    AnchorConfig,
    Anchors,
)
from drake_hiergrasp.features.learning import STRATEGIES
from drake_hiergrasp.features.model import (
    EFFECTORS,
    EffectorModel,
    FeatureConfig,
    GraspModel,
    HandPosture,
)
from drake_hiergrasp.features.tracing import LOCATE_BY
from drake_hiergrasp.perception.masked_cnn import CropConfig, PerceptionConfig
from drake_hiergrasp.perception.segmentation import SegmentationConfig
from drake_hiergrasp.robot.joints import HAND_JOINTS

MODEL_FORMAT = "drake_hiergrasp.grasp_model"
MODEL_VERSION = 1


def save_model(model: GraspModel, path: str | Path, overwrite: bool = False) -> Path:
    """Writes ``model`` to ``path`` (.npz). Refuses to replace a file unless ``overwrite``."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    if path.is_dir():
        raise ModelFileError(f"{path} is a folder; give the model file to write (.npz)")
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
        "conv5_reference": model.conv5_reference,
        "anchors": None if model.anchors is None else model.anchors.to_json(),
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


STAGE_CHANNELS = {
    "squeezenet1_1": {
        "conv1": 64,
        "fire2": 128,
        "fire3": 128,
        "fire4": 256,
        "fire5": 256,
        "fire6": 384,
        "fire7": 384,
        "fire8": 512,
        "fire9": 512,
    },
    "alexnet": {"conv1": 64, "conv2": 192, "conv3": 384, "conv4": 256, "conv5": 256},
    "vgg19": {
        f"conv{b}_{c}": ch
        for b, (n, ch) in enumerate(zip((2, 2, 4, 4, 4), (64, 128, 256, 512, 512)), start=1)
        for c in range(1, n + 1)
    },
}
"""Output channels of each stage of each backbone: the range of a model's filter indices."""
OBJECT_TYPES = ("cylinder", "cuboid")
POSITIVE = {"n5", "n4", "n3", "n", "eps", "min_votes", "min_records", "stride", "size"}
POSITIVE |= {"ransac_iterations", "plane_distance", "max_height", "min_side"}
FRACTIONS = {"min_located_fraction", "min_plane_fraction", "ring_fraction"}
FRACTIONS |= {"locate_top_fraction", "quantile"}
CHOICES = {"keep": ("all", "largest"), "locate_by": LOCATE_BY, "hand_anchor": HAND_ANCHORS}
MAX_OFFSET_M = 1.0
"""A feature-to-effector offset longer than this (m) is refused as nonsense."""
MAX_UNCOMPRESSED = 256 << 20
"""A model archive that unpacks to more than this many bytes is refused."""
ARRAY_NAMES = {f"{e}/{k}" for e in EFFECTORS for k in ("offsets_T", "variance")} | {
    "meta",
    "posture/R_GH",
    "posture/q_hand",
    "posture/p_GH",
}


def load_model(path: str | Path, backbone: str | None = None) -> GraspModel:
    """Reads and checks a model; with ``backbone`` given, refuses one trained with another
    backbone. Every problem raises ``ModelFileError`` naming the file and the field."""
    path = Path(path)
    if path.is_dir():
        raise ModelFileError(f"{path} is a folder, not a model file; give the .npz file")
    if not path.is_file():
        raise ModelFileError(f"no model file {path}; train one with 'hiergrasp train'")
    meta, arrays = _read_archive(path)
    return _model_from(path, meta, arrays, backbone)


def _read_archive(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """The metadata and arrays of a model file, after checking the archive's CRCs."""
    retrain = "it is damaged or truncated: retrain it ('hiergrasp train')"
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError as e:
        raise ModelFileError(f"cannot read model file {path}: {e.strerror or e}") from None
    if magic != b"PK\x03\x04":
        raise ModelFileError(
            f"{path} is not a drake_hiergrasp model file (not an .npz archive); {retrain}"
        )
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            names = [i.filename for i in infos]
            if len(set(names)) != len(names):
                raise ModelFileError(f"{path}: the archive lists a member twice; {retrain}")
            unknown = sorted(n for n in names if n.removesuffix(".npy") not in ARRAY_NAMES)
            if unknown or not all(n.endswith(".npy") for n in names):
                raise ModelFileError(f"{path}: unexpected members {unknown[:3]}; {retrain}")
            if sum(i.file_size for i in infos) > MAX_UNCOMPRESSED:
                raise ModelFileError(f"{path}: the archive unpacks to more than 256 MB; {retrain}")
            bad = zf.testzip()  # reads every member and checks its CRC-32
            if bad is not None:
                raise ModelFileError(f"{path}: member '{bad}' fails its checksum; {retrain}")
        with np.load(path, allow_pickle=False) as z:
            if "meta" not in z.files:
                raise ModelFileError(f"{path} lacks the field 'meta'; {retrain}")
            raw = z["meta"]
            arrays = {k: z[k] for k in z.files if k != "meta"}
    except ModelFileError:
        raise
    except (
        zipfile.BadZipFile,
        zlib.error,
        NotImplementedError,
        RuntimeError,
        OSError,
        EOFError,
        ValueError,
        KeyError,
        SyntaxError,
        tokenize.TokenError,
        MemoryError,
        OverflowError,
        UnicodeDecodeError,
    ) as e:
        raise ModelFileError(
            f"{path} is not a readable model file ({type(e).__name__}: {_first_line(e)}); {retrain}"
        ) from None
    if raw.shape != () or raw.dtype.kind != "U":
        raise ModelFileError(f"{path}: field 'meta' must be one JSON string; {retrain}")
    try:
        meta = json.loads(str(raw))
    except ValueError as e:
        raise ModelFileError(f"{path}: field 'meta' is not valid JSON ({e}); {retrain}") from None
    if not isinstance(meta, dict):
        raise ModelFileError(
            f"{path}: field 'meta' must be a JSON object, got {type(meta).__name__}; {retrain}"
        )
    return meta, arrays


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


class _Checker:
    """Type and range checks of the metadata, each failure naming the file and field."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, field: str, what: str):
        raise ModelFileError(f"{self.path}: field '{field}' {what}; retrain the model")

    def get(self, d: dict, key: str, field: str):
        if key not in d:
            self.fail(field, "is missing")
        return d[key]

    def str_(self, v, field: str, choices=None) -> str:
        if not isinstance(v, str):
            self.fail(field, f"must be a string, got {type(v).__name__}")
        if choices is not None and v not in choices:
            self.fail(field, f"is {v!r}, not one of {tuple(choices)}")
        return v

    def int_(self, v, field: str, lo=None, hi=None) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(field, f"must be an integer, got {type(v).__name__}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            self.fail(field, f"is {v}, out of range [{lo}, {hi}]")
        return v

    def list_(self, v, field: str) -> list:
        if not isinstance(v, list):
            self.fail(field, f"must be a list, got {type(v).__name__}")
        return v

    def dataclass_(self, cls, d, field: str):
        """An instance of dataclass ``cls`` from ``d``, each value of its default's type
        (ints may stand for floats), numbers finite and not negative."""
        if not isinstance(d, dict):
            self.fail(field, f"must be an object, got {type(d).__name__}")
        defaults = cls()
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            self.fail(f"{field}.{unknown[0]}", "is not a known parameter")
        kwargs = {}
        for k, v in d.items():
            want = type(getattr(defaults, k))
            f = f"{field}.{k}"
            if want is bool:
                if not isinstance(v, bool):
                    self.fail(f, f"must be true or false, got {v!r}")
            elif want in (int, float):
                ok = isinstance(v, int | float) and not isinstance(v, bool)
                if not ok or (want is int and not isinstance(v, int)):
                    self.fail(f, f"must be a number ({want.__name__}), got {v!r}")
                if not is_finite_number(v) or v < 0:
                    self.fail(f, f"must be finite and not negative, got {v!r}")
                if k in POSITIVE and v <= 0:
                    self.fail(f, f"must be positive, got {v!r}")
                if k in FRACTIONS and v > 1:
                    self.fail(f, f"must be a fraction in [0, 1], got {v!r}")
            elif want is str:
                self.str_(v, f, CHOICES.get(k))
            elif want in (list, tuple):
                default = list(getattr(defaults, k))
                self.list_(v, f)
                if len(v) != len(default) or not all(is_finite_number(x) for x in v):
                    self.fail(f, f"must be {len(default)} finite numbers, got {v!r}")
                v = want(v)
            elif getattr(defaults, k) is None and v is not None:
                self.fail(f, f"is a run-time option a model does not store, got {v!r}")
            kwargs[k] = v
        return cls(**kwargs)

    def array(self, arrays: dict, key: str, shape: tuple, allow_nan: bool = False):
        """A float array of ``shape`` (None: any length), finite (NaN if ``allow_nan``)."""
        if key not in arrays:
            self.fail(key, "is missing")
        a = arrays[key]
        if a.dtype.kind != "f":
            self.fail(key, f"must hold floats, got dtype {a.dtype}")
        if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
            want = tuple("*" if s is None else s for s in shape)
            self.fail(key, f"has shape {a.shape}, expected {want}")
        a = a.astype(np.float64)
        ok = np.isfinite(a) | (np.isnan(a) if allow_nan else False)
        if not ok.all():
            self.fail(key, "holds NaN or infinite values" if not allow_nan else "holds inf")
        return a


def _model_from(path: Path, meta: dict, arrays: dict, backbone: str | None) -> GraspModel:
    c = _Checker(path)
    if meta.get("format") != MODEL_FORMAT:
        raise ModelFileError(f"{path} is not a drake_hiergrasp grasp model")
    if meta.get("version") != MODEL_VERSION:
        raise ModelFileError(
            f"{path} has model format version {meta.get('version')!r}, this "
            f"drake_hiergrasp reads version {MODEL_VERSION}; retrain it"
        )
    net = c.str_(c.get(meta, "backbone", "backbone"), "backbone", STAGE_CHANNELS)
    if backbone is not None and net != backbone:
        raise ModelFileError(
            f"{path} was trained with backbone '{net}', not "
            f"'{backbone}'; use that backbone or retrain the model"
        )
    channels = STAGE_CHANNELS[net]
    roles = c.list_(c.get(meta, "roles", "roles"), "roles")
    if len(roles) != 3:
        c.fail("roles", f"must name 3 layers (conv-3, conv-4, conv-5 roles), got {len(roles)}")
    for k, r in enumerate(roles):
        c.str_(r, f"roles[{k}]", channels)
    n_role = {3: channels[roles[0]], 4: channels[roles[1]], 5: channels[roles[2]]}
    # Any registered learning strategy's models load; it says how their features vote.
    method = c.str_(c.get(meta, "method", "method"), "method", STRATEGIES)
    object_type = c.str_(c.get(meta, "object_type", "object_type"), "object_type", OBJECT_TYPES)
    config = c.dataclass_(FeatureConfig, c.get(meta, "config", "config"), "config")
    if config.locate_at != "image" and config.locate_at not in channels:
        c.fail("config.locate_at", f"is {config.locate_at!r}, not 'image' or a layer of {net}")

    def filt(v, field: str, level: int) -> int:
        return c.int_(v, field, 0, n_role[level] - 1)

    conv5 = [filt(f, f"conv5[{k}]", 5) for k, f in enumerate(c.list_(meta.get("conv5"), "conv5"))]
    tree_raw = c.get(meta, "tree", "tree")
    if not isinstance(tree_raw, dict):
        c.fail("tree", f"must be an object, got {type(tree_raw).__name__}")
    tree = {}
    for key, children in tree_raw.items():
        parts = key.split("/")
        if not 1 <= len(parts) <= 2 or not all(p.isdigit() for p in parts):
            c.fail(f"tree.{key}", "is not a 'f5' or 'f5/f4' key")
        level = 4 if len(parts) == 1 else 3
        kids = c.list_(children, f"tree.{key}")
        tree[key] = [filt(f, f"tree.{key}[{k}]", level) for k, f in enumerate(kids)]
    records = c.list_(c.get(meta, "training_records", "training_records"), "training_records")
    for k, r in enumerate(records):
        c.str_(r, f"training_records[{k}]")

    feats_meta = c.get(meta, "effectors", "effectors")
    if not isinstance(feats_meta, dict):
        c.fail("effectors", f"must be an object, got {type(feats_meta).__name__}")
    effectors = {}
    for e in EFFECTORS:
        raw = c.list_(c.get(feats_meta, e, f"effectors.{e}"), f"effectors.{e}")
        feats = []
        for k, f in enumerate(raw):
            field = f"effectors.{e}[{k}]"
            c.list_(f, field)
            if len(f) == 2 and isinstance(f[0], int) and f[0] < 0:  # individual filter
                layer = -c.int_(f[0], field, -5, -3)
                feats.append((-layer, filt(f[1], field, layer)))
            elif 1 <= len(f) <= 3:
                feats.append(tuple(filt(v, field, 5 - j) for j, v in enumerate(f)))
            else:
                c.fail(field, f"is not a feature key, got {f!r}")
        offs = c.array(arrays, f"{e}/offsets_T", (len(feats), None, 3), allow_nan=True)
        var = c.array(arrays, f"{e}/variance", (len(feats),))
        if (var < 0).any():
            c.fail(f"{e}/variance", "holds negative values")
        located = np.isfinite(offs).all(axis=2)
        if (np.isnan(offs).any(axis=2) & ~np.isnan(offs).all(axis=2)).any():
            c.fail(f"{e}/offsets_T", "holds partly-NaN offsets (a 3-vector is located or not)")
        if len(feats) and not located.any(axis=1).all():
            c.fail(f"{e}/offsets_T", "has a feature that was never located (all NaN)")
        if located.any() and np.abs(offs[located]).max() > MAX_OFFSET_M:
            c.fail(f"{e}/offsets_T", f"holds offsets longer than {MAX_OFFSET_M} m")
        effectors[e] = EffectorModel(feats, offs, var)

    posture = None
    if "posture/R_GH" in arrays:
        R_GH = c.array(arrays, "posture/R_GH", (3, 3))
        X = np.eye(4)
        X[:3, :3] = R_GH
        try:
            check_rigid(X, "", ModelFileError)
        except ModelFileError:
            c.fail("posture/R_GH", f"is not a rotation matrix (tolerance {RIGID_TOL:g})")
        q_hand = c.array(arrays, "posture/q_hand", (len(HAND_JOINTS),))
        if np.abs(q_hand).max(initial=0) > 2 * np.pi:
            c.fail("posture/q_hand", "holds joint angles beyond 2 pi rad")
        p_GH = None
        if "posture/p_GH" in arrays:
            p_GH = c.array(arrays, "posture/p_GH", (3,))
            if np.abs(p_GH).max() > MAX_OFFSET_M:
                c.fail("posture/p_GH", f"is further than {MAX_OFFSET_M} m")
        posture = HandPosture(R_GH, q_hand, p_GH)
    elif "posture/q_hand" in arrays or "posture/p_GH" in arrays:
        c.fail("posture/R_GH", "is missing (the other posture arrays are there)")

    pc = c.get(meta, "perception", "perception")
    if not isinstance(pc, dict):
        c.fail("perception", f"must be an object, got {type(pc).__name__}")
    seg = c.dataclass_(
        SegmentationConfig,
        c.get(pc, "segmentation", "perception.segmentation"),
        "perception.segmentation",
    )
    crop_d = c.get(pc, "crop", "perception.crop")
    if isinstance(crop_d, dict) and "scene_scale" not in crop_d:
        # Saved before CropConfig.scene_scale: such a model saw every mask at ``size``.
        crop_d = crop_d | {"scene_scale": 1.0}
    crop = c.dataclass_(CropConfig, crop_d, "perception.crop")
    unknown = sorted(set(pc) - {"segmentation", "crop", "working_width"})
    if unknown:
        c.fail(f"perception.{unknown[0]}", "is not a known field")
    width = PerceptionConfig.working_width
    if "working_width" in pc:  # older models lack it
        width = c.int_(pc["working_width"], "perception.working_width", 64, 8192)
    try:
        perception = PerceptionConfig(segmentation=seg, crop=crop, working_width=width)
    except (TypeError, ValueError) as e:
        c.fail("perception", f"is not usable ({_first_line(e)})")
    return GraspModel(
        method=method,
        object_type=object_type,
        backbone=net,
        roles=tuple(roles),
        config=config,
        conv5=conv5,
        tree=tree,
        effectors=effectors,
        training_records=list(records),
        perception=perception,
        posture=posture,
        conv5_reference=_reference(meta.get("conv5_reference"), len(conv5), path),
        voting=STRATEGIES[method].voting,
        anchors=_anchors(c, meta.get("anchors")),
    )


def _anchors(c: _Checker, d) -> Anchors | None:
    """The optional ``anchors`` (``features.anchoring``): a rule (anchor name, offset) per
    end effector and axis, offsets within ``MAX_OFFSET_M`` (fractions of the top within
    [0, 2])."""
    if d is None:
        return None
    if not isinstance(d, dict):
        c.fail("anchors", f"must be an object, got {type(d).__name__}")
    config = c.dataclass_(AnchorConfig, c.get(d, "config", "anchors.config"), "anchors.config")
    snap = c.get(d, "snap", "anchors.snap")
    if not isinstance(snap, bool):
        c.fail("anchors.snap", f"must be true or false, got {snap!r}")
    rules_in = c.get(d, "rules", "anchors.rules")
    if not isinstance(rules_in, dict) or set(rules_in) != set(EFFECTORS):
        c.fail("anchors.rules", f"must have one entry per end effector {EFFECTORS}")
    rules = {}
    for e in EFFECTORS:
        r = rules_in[e]
        if not isinstance(r, dict) or set(r) != set(ANCHOR_AXES):
            c.fail(f"anchors.rules.{e}", f"must have one rule per axis {ANCHOR_AXES}")
        rules[e] = {}
        for axis in ANCHOR_AXES:
            f = f"anchors.rules.{e}.{axis}"
            rule = c.list_(r[axis], f)
            names = UP_ANCHORS if axis == "up" else HORIZONTAL_ANCHORS
            if len(rule) != 2 or not is_finite_number(rule[1]):
                c.fail(f, f"must be [anchor, offset], got {rule!r}")
            name = c.str_(rule[0], f"{f}[0]", names)
            limit = 2.0 if name == "fraction" else MAX_OFFSET_M
            if abs(rule[1]) > limit:
                c.fail(f"{f}[1]", f"is {rule[1]!r}, beyond {limit}")
            rules[e][axis] = (name, float(rule[1]))
    spread = d.get("spread", {})
    direction = _directions(c, d.get("direction"), "anchors.direction")
    max_size = d.get("max_size")
    if max_size is not None and not (is_finite_number(max_size) and 0 < max_size <= MAX_OFFSET_M):
        c.fail("anchors.max_size", f"must be a length in (0, {MAX_OFFSET_M}] m, got {max_size!r}")
    line = _directions(c, d.get("line"), "anchors.line")
    line_frame = c.str_(d.get("line_frame", LINE_FRAMES[0]), "anchors.line_frame", LINE_FRAMES)
    spread = spread if isinstance(spread, dict) else {}
    return Anchors(
        rules,
        snap,
        config,
        spread,
        direction,
        None if max_size is None else float(max_size),
        line,
        line_frame,
    )


def _directions(c: _Checker, v, field: str) -> tuple[float, float, float, float] | None:
    """An optional pair of 2-D directions (``Anchors.direction``, ``Anchors.line``): 4
    numbers in [-1, 1], or None."""
    if v is None:
        return None
    v = c.list_(v, field)
    if len(v) != 4 or not all(is_finite_number(x) and abs(x) <= 1 for x in v):
        c.fail(field, f"must be 4 numbers in [-1, 1], got {v!r}")
    return tuple(float(x) for x in v)


def _reference(values, n: int, path: Path) -> list[float] | None:
    """The optional ``conv5_reference``: n positive finite numbers, or None."""
    if values is None:
        return None
    ok = isinstance(values, list) and len(values) == n
    ok = ok and all(is_finite_number(v) and v > 0 for v in values)
    if not ok:
        raise ModelFileError(
            f"{path}: field 'conv5_reference' must be {n} positive numbers (one per conv-5 "
            "filter); retrain the model"
        )
    return [float(v) for v in values]
