"""The R2 grasping dataset on disk: one HDF5 file (h5py), a versioned schema, a reader.

Layout (N records, H x W images, M hand frames)::

    /                      attrs: format, schema_version, created, package_version,
                                  config (JSON of the generator's DatasetConfig),
                                  joint_names (JSON), hand_frames (JSON)
    color        (N, H, W, 3) uint8     RGB, gzip
    depth        (N, H, W)    float32   metres, NaN = no return, gzip + shuffle
    label        (N, H, W)    int16     render label (body index) of each pixel
    K            (N, 3, 3)    float64   intrinsics
    X_WC         (N, 4, 4)    float64   camera optical frame in world
    X_WO         (N, 4, 4)    float64   target object in world
    q            (N, nq)      float64   demonstrated R2 joint positions (joint_names order)
    X_CF         (N, M, 4, 4) float64   every hand frame in the camera frame (hand_frames)
    p_CH, p_CT, p_CI (N, 3)   float64   hand frame, thumb tip, index tip in the camera frame
    object_name, object_type, split, record_id, lights, scene_objects  (N,) UTF-8 strings
    object_label (N,) int32, seed (N,) int64, demo_attempts (N,) int32,
    demo_min_distance (N,) float64

``split`` is ``single`` (one object on the table), ``clutter`` (the target among
distractors) or ``novel`` (objects never used in training). ``lights`` and
``scene_objects`` are JSON. Readers refuse other schema versions, truncated files and
missing fields with a ``DatasetError`` that says what to do.
"""

from __future__ import annotations

import datetime
import json
import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from pydrake.math import RigidTransform

from drake_hiergrasp import __version__
from drake_hiergrasp.errors import DatasetError
from drake_hiergrasp.sensing.rgbd import RgbdFrame

FORMAT = "drake_hiergrasp.r2_grasp_dataset"
SCHEMA_VERSION = 1

IMAGE_FIELDS = {"color": np.uint8, "depth": np.float32, "label": np.int16}
ARRAY_FIELDS = {
    "K": (3, 3),
    "X_WC": (4, 4),
    "X_WO": (4, 4),
    "p_CH": (3,),
    "p_CT": (3,),
    "p_CI": (3,),
}
STRING_FIELDS = ("object_name", "object_type", "split", "record_id", "lights", "scene_objects")
SCALAR_FIELDS = {
    "object_label": np.int32,
    "seed": np.int64,
    "demo_attempts": np.int32,
    "demo_min_distance": np.float64,
}
REQUIRED = (
    tuple(IMAGE_FIELDS) + tuple(ARRAY_FIELDS) + STRING_FIELDS + tuple(SCALAR_FIELDS) + ("q", "X_CF")
)


@dataclass
class GraspRecord:
    """One demonstrated grasp (or, for ``novel``, a scene with its demonstration)."""

    record_id: str
    split: str
    object_name: str
    object_type: str
    frame: RgbdFrame
    X_WO: RigidTransform
    q: np.ndarray
    joint_names: list[str]
    X_CF: dict[str, np.ndarray]
    """4x4 pose in the camera frame of each hand frame, by name."""
    p_CH: np.ndarray
    p_CT: np.ndarray
    p_CI: np.ndarray
    object_label: int
    lights: list[dict]
    scene_objects: list[dict]
    seed: int
    demo_attempts: int
    demo_min_distance: float

    @property
    def targets_C(self) -> dict[str, np.ndarray]:
        """Hand frame, thumb tip and index tip in the camera frame."""
        return {"hand_frame": self.p_CH, "thumb_tip": self.p_CT, "index_tip": self.p_CI}

    def object_mask(self) -> np.ndarray:
        """Pixels that see the target object."""
        return self.frame.label == self.object_label


def _str_dtype():
    return h5py.string_dtype(encoding="utf-8")


class DatasetWriter:
    """Appends records to a new dataset file; never overwrites an existing one.

    The file is written as ``<path>.partial`` and renamed when ``close()`` succeeds, so an
    interrupted build never leaves a file that looks complete.
    """

    def __init__(
        self,
        path: str | Path,
        config: dict,
        joint_names: list[str],
        hand_frames: list[str],
        image_size: tuple[int, int],
        overwrite: bool = False,
    ):
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise FileExistsError(
                f"dataset {self.path} already exists; choose another "
                "path or pass overwrite (CLI: --force) to replace it"
            )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self.f = h5py.File(self.partial, "w")
        self.f.attrs.update(
            format=FORMAT,
            schema_version=SCHEMA_VERSION,
            package_version=__version__,
            created=datetime.datetime.now(datetime.UTC).isoformat(),
            config=json.dumps(config),
            joint_names=json.dumps(joint_names),
            hand_frames=json.dumps(hand_frames),
        )
        h, w = image_size
        self.n = 0
        self._joint_names = joint_names
        self._hand_frames = hand_frames
        opts = dict(compression="gzip", compression_opts=4)
        self.f.create_dataset(
            "color", (0, h, w, 3), np.uint8, maxshape=(None, h, w, 3), chunks=(1, h, w, 3), **opts
        )
        self.f.create_dataset(
            "depth",
            (0, h, w),
            np.float32,
            maxshape=(None, h, w),
            chunks=(1, h, w),
            shuffle=True,
            **opts,
        )
        self.f.create_dataset(
            "label", (0, h, w), np.int16, maxshape=(None, h, w), chunks=(1, h, w), **opts
        )
        for name, shape in ARRAY_FIELDS.items():
            self.f.create_dataset(name, (0, *shape), np.float64, maxshape=(None, *shape))
        self.f.create_dataset(
            "q", (0, len(joint_names)), np.float64, maxshape=(None, len(joint_names))
        )
        self.f.create_dataset(
            "X_CF", (0, len(hand_frames), 4, 4), np.float64, maxshape=(None, len(hand_frames), 4, 4)
        )
        for name in STRING_FIELDS:
            self.f.create_dataset(name, (0,), _str_dtype(), maxshape=(None,))
        for name, dtype in SCALAR_FIELDS.items():
            self.f.create_dataset(name, (0,), dtype, maxshape=(None,))

    def append(self, r: GraspRecord) -> None:
        """Adds one record."""
        i = self.n
        values = {
            "color": r.frame.color,
            "depth": r.frame.depth,
            "label": r.frame.label.astype(np.int16),
            "K": r.frame.K,
            "X_WC": r.frame.X_WC.GetAsMatrix4(),
            "X_WO": r.X_WO.GetAsMatrix4(),
            "p_CH": r.p_CH,
            "p_CT": r.p_CT,
            "p_CI": r.p_CI,
            "q": r.q,
            "X_CF": np.stack([r.X_CF[n] for n in self._hand_frames]),
            "object_name": r.object_name,
            "object_type": r.object_type,
            "split": r.split,
            "record_id": r.record_id,
            "lights": json.dumps(r.lights),
            "scene_objects": json.dumps(r.scene_objects),
            "object_label": r.object_label,
            "seed": r.seed,
            "demo_attempts": r.demo_attempts,
            "demo_min_distance": r.demo_min_distance,
        }
        if list(r.joint_names) != self._joint_names:
            raise ValueError("record joint names differ from the dataset's")
        for name, value in values.items():
            ds = self.f[name]
            ds.resize(i + 1, axis=0)
            ds[i] = value
        self.n += 1

    def close(self) -> Path:
        """Finishes the file and moves it to its final path."""
        self.f.attrs["num_records"] = self.n
        self.f.close()
        os.replace(self.partial, self.path)
        return self.path

    def abort(self) -> None:
        """Drops the partial file."""
        try:
            self.f.close()
        finally:
            self.partial.unlink(missing_ok=True)


class GraspDataset:
    """Read access to a dataset file: ``len``, indexing, iteration, selection.

    >>> ds = GraspDataset.open("data/r2_grasps.h5")
    >>> cylinders = ds.select(grasp_type="cylinder", split="single")
    >>> record = ds[cylinders[0]]
    """

    def __init__(self, path: Path, f: h5py.File):
        self.path = path
        self.f = f
        self.joint_names = json.loads(f.attrs["joint_names"])
        self.hand_frames = json.loads(f.attrs["hand_frames"])
        self.config = json.loads(f.attrs["config"])
        self._meta = {
            name: np.array([s.decode() if isinstance(s, bytes) else s for s in f[name][()]])
            for name in ("object_name", "object_type", "split", "record_id")
        }

    @classmethod
    def open(cls, path: str | Path) -> GraspDataset:
        """Opens and checks a dataset file."""
        path = Path(path)
        if not path.is_file():
            raise DatasetError(f"no dataset at {path}; build one with 'hiergrasp dataset build'")
        try:
            f = h5py.File(path, "r")
        except OSError as e:
            msg = str(e)
            why = "it is truncated" if "truncated" in msg else "it is not a readable HDF5 file"
            raise DatasetError(
                f"cannot read dataset {path}: {why} ({msg.splitlines()[0]}); "
                "rebuild it with 'hiergrasp dataset build'"
            ) from None
        try:
            if f.attrs.get("format") != FORMAT:
                raise DatasetError(
                    f"{path} is not an R2 grasp dataset (format attribute "
                    f"{f.attrs.get('format')!r})"
                )
            version = int(f.attrs.get("schema_version", -1))
            if version != SCHEMA_VERSION:
                raise DatasetError(
                    f"{path} has schema version {version}, this drake_hiergrasp reads "
                    f"version {SCHEMA_VERSION}; rebuild it with 'hiergrasp dataset build'"
                )
            missing = [k for k in REQUIRED if k not in f]
            if missing:
                raise DatasetError(
                    f"{path} lacks the fields {missing}; it is incomplete, rebuild it"
                )
            n = int(f.attrs.get("num_records", -1))
            lengths = {k: f[k].shape[0] for k in REQUIRED}
            if n < 0 or any(v != n for v in lengths.values()):
                raise DatasetError(
                    f"{path} is inconsistent (num_records {n}, field "
                    f"lengths {sorted(set(lengths.values()))}); rebuild it"
                )
            for name in ("joint_names", "hand_frames", "config"):
                if name not in f.attrs:
                    raise DatasetError(f"{path} lacks the attribute '{name}'; rebuild it")
            return cls(path, f)
        except DatasetError:
            f.close()
            raise
        except (OSError, KeyError) as e:
            f.close()
            raise DatasetError(
                f"cannot read dataset {path}: {e}; it is probably truncated or corrupt, rebuild it"
            ) from None

    def close(self) -> None:
        self.f.close()

    def __enter__(self) -> GraspDataset:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __len__(self) -> int:
        return len(self._meta["record_id"])

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def select(
        self,
        object_name: str | None = None,
        grasp_type: str | None = None,
        split: str | None = None,
        exclude_object: str | None = None,
    ) -> list[int]:
        """Indices of the records matching every given criterion."""
        keep = np.ones(len(self), bool)
        if object_name is not None:
            keep &= self._meta["object_name"] == object_name
        if exclude_object is not None:
            keep &= self._meta["object_name"] != exclude_object
        if grasp_type is not None:
            keep &= self._meta["object_type"] == grasp_type
        if split is not None:
            keep &= self._meta["split"] == split
        return [int(i) for i in np.nonzero(keep)[0]]

    def index_of(self, record_id: str) -> int:
        """The index of the record with this id (``DatasetError`` if there is none)."""
        hits = np.nonzero(self._meta["record_id"] == record_id)[0]
        if len(hits) == 0:
            raise DatasetError(f"{self.path}: no record '{record_id}'")
        return int(hits[0])

    def objects(self, split: str | None = None, grasp_type: str | None = None) -> list[str]:
        """Object names (in first-appearance order) of the selected records."""
        names = self._meta["object_name"][self.select(grasp_type=grasp_type, split=split)]
        return list(dict.fromkeys(names.tolist()))

    def counts(self) -> dict[str, dict[str, int]]:
        """Records per split and object name."""
        out: dict[str, dict[str, int]] = {}
        for split, name in zip(self._meta["split"], self._meta["object_name"]):
            out.setdefault(str(split), {}).setdefault(str(name), 0)
            out[str(split)][str(name)] += 1
        return out

    def meta(self, field: str) -> np.ndarray:
        """The per-record strings of ``object_name``, ``object_type``, ``split``,
        ``record_id``."""
        return self._meta[field]

    def __getitem__(self, i: int) -> GraspRecord:
        if not -len(self) <= i < len(self):
            raise IndexError(f"record {i} of {len(self)}")
        f = self.f
        try:
            frame = RgbdFrame(
                f["color"][i],
                f["depth"][i],
                f["K"][i],
                RigidTransform(f["X_WC"][i]),
                f["label"][i].astype(np.int32),
            )
            X_CF = f["X_CF"][i]
            return GraspRecord(
                record_id=str(self._meta["record_id"][i]),
                split=str(self._meta["split"][i]),
                object_name=str(self._meta["object_name"][i]),
                object_type=str(self._meta["object_type"][i]),
                frame=frame,
                X_WO=RigidTransform(f["X_WO"][i]),
                q=f["q"][i],
                joint_names=self.joint_names,
                X_CF={n: X_CF[k] for k, n in enumerate(self.hand_frames)},
                p_CH=f["p_CH"][i],
                p_CT=f["p_CT"][i],
                p_CI=f["p_CI"][i],
                object_label=int(f["object_label"][i]),
                lights=json.loads(_decode(f["lights"][i])),
                scene_objects=json.loads(_decode(f["scene_objects"][i])),
                seed=int(f["seed"][i]),
                demo_attempts=int(f["demo_attempts"][i]),
                demo_min_distance=float(f["demo_min_distance"][i]),
            )
        except OSError as e:
            raise DatasetError(
                f"cannot read record {i} of {self.path}: {e}; the file is "
                "probably truncated or corrupt, rebuild it"
            ) from None


def _decode(s) -> str:
    return s.decode() if isinstance(s, bytes) else s
