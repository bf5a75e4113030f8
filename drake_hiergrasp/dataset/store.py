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
``scene_objects`` are JSON.

**Integrity.** The file starts with a 512-byte HDF5 user block (HDF5 itself skips it) that
holds a seal written after the file is closed: a magic line, the schema version, the
file's length and the SHA-256 of every byte after the user block. ``GraspDataset.open``
checks the seal *before* h5py parses anything (a damaged HDF5 file can make the HDF5
library spin for minutes while reading attributes, out of reach of Ctrl-C), then checks
every field's kind, shape and dtype, the attributes' JSON, and the geometry of every
record (poses rigid within ``errors.RIGID_TOL``, intrinsics with positive focal lengths
and the principal point in the image, finite positions and joints). Readers refuse other
schema versions, unsealed (older) files, truncated or corrupt files and missing or
malformed fields with a ``DatasetError`` naming the file and field and saying what to do.
Anyone who edits a dataset on purpose (with h5py) re-seals it with ``seal_dataset``.
"""

from __future__ import annotations

import datetime
import fcntl
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from pydrake.math import RigidTransform

from drake_hiergrasp import __version__
from drake_hiergrasp.errors import DatasetError, check_intrinsics, check_rigid
from drake_hiergrasp.sensing.frame import RgbdFrame

FORMAT = "drake_hiergrasp.r2_grasp_dataset"
SCHEMA_VERSION = 2
"""2: sealed (user-block checksum), see the module docstring. 1: unsealed."""
USERBLOCK = 512
SEAL_MAGIC = b"DRAKE_HIERGRASP_DATASET_SEAL\n"
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
EDITED = (
    "the file is corrupt, or was edited without re-sealing it with "
    "drake_hiergrasp.dataset.store.seal_dataset"
)
REBUILD = "rebuild it with 'hiergrasp dataset build --force'"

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


def _sha256_after_userblock(path: Path) -> tuple[str, int]:
    """SHA-256 of the bytes after the user block, and the file's length (read in chunks,
    so Ctrl-C stops it)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        fh.seek(USERBLOCK)
        while chunk := fh.read(1 << 20):
            h.update(chunk)
        length = fh.tell()
    return h.hexdigest(), length


def seal_dataset(path: str | Path) -> None:
    """Writes the seal (schema version, length, SHA-256) into the file's user block.

    The writer does this when it closes; call it after editing a dataset with h5py."""
    path = Path(path)
    digest, length = _sha256_after_userblock(path)
    record = (
        SEAL_MAGIC
        + json.dumps(
            {"schema_version": SCHEMA_VERSION, "length": length, "sha256": digest}
        ).encode()
    )
    with open(path, "r+b") as fh:
        head = fh.read(USERBLOCK)
        if len(head) < USERBLOCK or head.startswith(HDF5_SIGNATURE):
            raise DatasetError(f"{path} has no user block to hold a seal; {REBUILD}")
        fh.seek(0)
        fh.write(record.ljust(USERBLOCK, b"\n"))


def verify_seal(path: Path) -> None:
    """Raises ``DatasetError`` unless ``path`` carries a seal that matches its bytes."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(USERBLOCK)
    except OSError as e:
        raise DatasetError(f"cannot read dataset {path}: {e.strerror or e}") from None
    if head.startswith(HDF5_SIGNATURE):
        raise DatasetError(
            f"{path} is an unsealed dataset (schema version 1, written by an older "
            f"drake_hiergrasp, no checksum to verify it against); upgrade it with "
            f"'hiergrasp dataset upgrade {path}' or {REBUILD}"
        )
    if not head.startswith(SEAL_MAGIC):
        why = "it is empty" if not head else "it does not start with a dataset seal"
        raise DatasetError(
            f"cannot read dataset {path}: {why}, so it is not an R2 grasp dataset or it is "
            f"corrupt; {REBUILD}"
        )
    try:
        seal = json.loads(head[len(SEAL_MAGIC) :].rstrip(b"\n\x00 ").decode())
        version, length, digest = seal["schema_version"], seal["length"], seal["sha256"]
        if not (isinstance(version, int) and isinstance(length, int) and isinstance(digest, str)):
            raise TypeError
    except (ValueError, KeyError, TypeError, UnicodeDecodeError):
        raise DatasetError(f"cannot read dataset {path}: its seal is damaged; {REBUILD}") from None
    if version != SCHEMA_VERSION:
        raise DatasetError(
            f"{path} has schema version {version}, this drake_hiergrasp reads version "
            f"{SCHEMA_VERSION}; {REBUILD}"
        )
    size = path.stat().st_size
    if size < length:
        raise DatasetError(
            f"cannot read dataset {path}: it is truncated ({size} of {length} bytes); {REBUILD}"
        )
    if size > length:
        raise DatasetError(
            f"cannot read dataset {path}: it has {size - length} bytes more than it was "
            f"written with ({EDITED}); {REBUILD}"
        )
    actual, _ = _sha256_after_userblock(path)
    if actual != digest:
        raise DatasetError(
            f"cannot read dataset {path}: its checksum does not match ({EDITED}); {REBUILD}"
        )


def upgrade_dataset(src: str | Path, dst: str | Path | None = None, timeout_s: float = 900) -> Path:
    """Copies an unsealed schema-1 dataset into a sealed schema-2 file (``dst``, default:
    replace ``src``) and checks it as ``GraspDataset.open`` does.

    An unverified HDF5 file can make h5py spin for minutes, out of reach of Ctrl-C, so the
    old file is read in a child process that is killed after ``timeout_s``."""
    src = Path(src)
    dst = Path(dst) if dst is not None else src
    if not src.is_file():
        raise DatasetError(f"no dataset at {src}")
    if dst != src and dst.exists():
        raise FileExistsError(f"{dst} exists; choose another --out")
    with open(src, "rb") as fh:
        if not fh.read(len(HDF5_SIGNATURE)) == HDF5_SIGNATURE:
            raise DatasetError(f"{src} is not an unsealed (schema 1) dataset; nothing to upgrade")
    partial = dst.with_name(dst.name + ".partial")
    lock = _lock_or_refuse(dst)
    try:
        error = _in_child(_copy_v1, (src, partial), timeout_s)
        if error is None:
            raise DatasetError(
                f"reading {src} did not finish in {timeout_s:.0f} s: it is probably corrupt; "
                f"{REBUILD}"
            )
        if error:
            raise DatasetError(f"cannot upgrade {src}: {error}; {REBUILD}")
        seal_dataset(partial)
        GraspDataset.open(partial).close()
        os.replace(partial, dst)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    finally:
        _release(lock)
    return dst


def _copy_v1(src: Path, partial: Path) -> str:
    """(In a child process) copies every field and attribute of a schema-1 file; returns
    an error message, "" when done."""
    with h5py.File(src, "r") as f, h5py.File(partial, "w", userblock_size=USERBLOCK) as g:
        if _decode(_scalar_attr(f, "format")) != FORMAT:
            return "it is not an R2 grasp dataset"
        if _scalar_attr(f, "schema_version") != 1:
            return f"schema version {_scalar_attr(f, 'schema_version')!r}, not 1"
        for name in f:
            f.copy(f[name], g, name=name)
        for k, v in f.attrs.items():
            g.attrs[k] = v
        g.attrs["schema_version"] = SCHEMA_VERSION
    return ""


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
        if self.path.is_dir():
            raise DatasetError(f"{self.path} is a folder; give the dataset file to write (.h5)")
        if self.path.exists() and not overwrite:
            raise FileExistsError(
                f"dataset {self.path} already exists; choose another "
                "path or pass overwrite (CLI: --force) to replace it"
            )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.partial = self.path.with_name(self.path.name + ".partial")
        self._lock = _lock_or_refuse(self.path)
        try:
            self.f = h5py.File(self.partial, "w", userblock_size=USERBLOCK)
        except OSError as e:
            self._lock.close()
            raise DatasetError(
                f"cannot write dataset {self.partial}: {e.strerror or e}; check the folder "
                "is writable"
            ) from None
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
        try:
            seal_dataset(self.partial)
            os.replace(self.partial, self.path)
        finally:
            _release(self._lock)
        return self.path

    def abort(self) -> None:
        """Drops the partial file."""
        try:
            self.f.close()
        finally:
            self.partial.unlink(missing_ok=True)
            _release(self._lock)


def _lock_or_refuse(path: Path):
    """An exclusive lock on ``<path>.lock`` held while a writer builds ``path``: a second
    build of the same file is refused with a clear line instead of colliding."""
    lock = open(path.with_name(path.name + ".lock"), "a")  # noqa: SIM115 (held open)
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        raise DatasetError(
            f"another build is writing {path} right now; wait for it to finish or choose "
            "another --out"
        ) from None
    return lock


def _release(lock) -> None:
    Path(lock.name).unlink(missing_ok=True)
    lock.close()


class GraspDataset:
    """Read access to a dataset file: ``len``, indexing, iteration, selection.

    >>> ds = GraspDataset.open("data/r2_grasps.h5")
    >>> cylinders = ds.select(grasp_type="cylinder", split="single")
    >>> record = ds[cylinders[0]]
    """

    def __init__(self, path: Path, f: h5py.File):
        self.path = path
        self.f = f
        self.joint_names = _json_attr(path, f, "joint_names", list, str)
        self.hand_frames = _json_attr(path, f, "hand_frames", list, str)
        self.config = _json_attr(path, f, "config", dict)
        self._meta = {
            name: np.array([_decode(s) for s in f[name][()]], dtype=object).astype(str)
            for name in ("object_name", "object_type", "split", "record_id")
        }

    OPEN_TIMEOUT_S = 30.0
    """How long the guarded first reading of a file's metadata may take (see ``open``)."""

    @classmethod
    def open(cls, path: str | Path, guard: bool = True) -> GraspDataset:
        """Opens and checks a dataset file (see the module docstring).

        The seal is verified first. Then, with ``guard`` (and where processes can fork),
        the HDF5 metadata and small arrays are read and checked once in a child process
        that is killed after ``OPEN_TIMEOUT_S``: h5py can spin for minutes, out of reach of
        Ctrl-C, on a file damaged before it was sealed; the parent only opens a file the
        child read to the end."""
        path = Path(path)
        if path.is_dir():
            raise DatasetError(f"{path} is a folder, not a dataset file; give the .h5 file")
        if not path.is_file():
            raise DatasetError(f"no dataset at {path}; build one with 'hiergrasp dataset build'")
        verify_seal(path)
        if guard and "fork" in _mp().get_all_start_methods():
            error = _in_child(_check_in_child, (path,), cls.OPEN_TIMEOUT_S)
            if error is None:
                raise DatasetError(
                    f"reading the metadata of {path} did not finish in "
                    f"{cls.OPEN_TIMEOUT_S:.0f} s: the file is corrupt; {REBUILD}"
                )
            if error:
                raise DatasetError(error)
        return cls._open(path)

    @classmethod
    def _open(cls, path: Path) -> GraspDataset:
        try:
            f = h5py.File(path, "r")
        except OSError as e:
            msg = str(e)
            why = "it is truncated" if "truncated" in msg else "it is not a readable HDF5 file"
            raise DatasetError(
                f"cannot read dataset {path}: {why} ({msg.splitlines()[0]}); {REBUILD}"
            ) from None
        try:
            _check_structure(path, f)
            ds = cls(path, f)
            _check_values(ds)
            return ds
        except DatasetError:
            f.close()
            raise
        except (OSError, KeyError, ValueError, TypeError, RuntimeError) as e:
            f.close()
            raise DatasetError(
                f"cannot read dataset {path}: {type(e).__name__}: {_first_line(e)}; it is "
                f"probably corrupt, {REBUILD}"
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
        if not isinstance(i, int | np.integer):
            raise TypeError(f"record index must be an integer, got {type(i).__name__}")
        if not -len(self) <= i < len(self):
            raise IndexError(f"record {i} of {len(self)}")
        i = int(i) % len(self)
        f = self.f
        where = f"{self.path}: record {i}"
        try:
            depth = f["depth"][i]
            bad = ~np.isnan(depth) & ~(np.isfinite(depth) & (depth > 0))
            if bad.any():
                raise DatasetError(
                    f"{where}: field 'depth' holds {int(bad.sum())} infinite or non-positive "
                    f"values (metres, NaN = no return); {REBUILD}"
                )
            frame = RgbdFrame(
                f["color"][i],
                depth,
                f["K"][i],
                RigidTransform(check_rigid(f["X_WC"][i], f"{where}: field 'X_WC'", DatasetError)),
                f["label"][i].astype(np.int32),
            )
            X_CF = f["X_CF"][i]
            return GraspRecord(
                record_id=str(self._meta["record_id"][i]),
                split=str(self._meta["split"][i]),
                object_name=str(self._meta["object_name"][i]),
                object_type=str(self._meta["object_type"][i]),
                frame=frame,
                X_WO=RigidTransform(
                    check_rigid(f["X_WO"][i], f"{where}: field 'X_WO'", DatasetError)
                ),
                q=f["q"][i],
                joint_names=self.joint_names,
                X_CF={n: X_CF[k] for k, n in enumerate(self.hand_frames)},
                p_CH=f["p_CH"][i],
                p_CT=f["p_CT"][i],
                p_CI=f["p_CI"][i],
                object_label=int(f["object_label"][i]),
                lights=_json_list(f["lights"][i], f"{where}: field 'lights'"),
                scene_objects=_json_list(f["scene_objects"][i], f"{where}: field 'scene_objects'"),
                seed=int(f["seed"][i]),
                demo_attempts=int(f["demo_attempts"][i]),
                demo_min_distance=float(f["demo_min_distance"][i]),
            )
        except DatasetError:
            raise
        except (OSError, ValueError, TypeError, KeyError, RuntimeError) as e:
            raise DatasetError(
                f"cannot read record {i} of {self.path}: {_first_line(e)}; the file is "
                f"probably corrupt, {REBUILD}"
            ) from None


def _mp():
    import multiprocessing

    return multiprocessing


def _in_child(fn, args: tuple, timeout_s: float) -> str | None:
    """Runs ``fn(*args)`` (which returns an error message, "" for none) in a forked child;
    its message, or None when it did not answer within ``timeout_s`` (it is killed)."""
    ctx = _mp().get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child_main, args=(child, fn, args), daemon=True)
    proc.start()
    child.close()
    try:
        if not parent.poll(timeout_s):
            return None
        try:
            return parent.recv()
        except EOFError:
            return f"the process reading it died (exit code {proc.exitcode})"
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join()
        parent.close()


def _child_main(conn, fn, args) -> None:
    try:
        conn.send(fn(*args))
    except BaseException as e:
        conn.send(f"{type(e).__name__}: {_first_line(e)}")
    finally:
        conn.close()
        os._exit(0)  # no atexit handlers or finalizers of the parent's state


def _check_in_child(path: Path) -> str:
    try:
        GraspDataset._open(path).close()
    except DatasetError as e:
        return str(e)
    return ""


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _json_attr(path: Path, f: h5py.File, name: str, kind: type, item: type | None = None):
    """A JSON attribute of the file, checked to be a ``kind`` (of ``item``s)."""
    if name not in f.attrs:
        raise DatasetError(f"{path} lacks the attribute '{name}'; {REBUILD}")
    raw = f.attrs[name]
    if isinstance(raw, np.ndarray) and raw.shape == ():
        raw = raw[()]
    if not isinstance(raw, str | bytes):
        raise DatasetError(f"{path}: attribute '{name}' must be JSON text; {REBUILD}")
    try:
        value = json.loads(_decode(raw))
    except (ValueError, UnicodeDecodeError) as e:
        raise DatasetError(
            f"{path}: attribute '{name}' is not valid JSON ({e}); {REBUILD}"
        ) from None
    if not isinstance(value, kind) or (item and not all(isinstance(v, item) for v in value)):
        what = kind.__name__ + (f" of {item.__name__}" if item else "")
        raise DatasetError(
            f"{path}: attribute '{name}' must be a JSON {what}, got {type(value).__name__}; "
            f"{REBUILD}"
        )
    return value


def _json_list(raw, where: str) -> list[dict]:
    try:
        value = json.loads(_decode(raw))
    except (ValueError, UnicodeDecodeError) as e:
        raise DatasetError(f"{where} is not valid JSON ({e}); {REBUILD}") from None
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise DatasetError(f"{where} must be a JSON list of objects; {REBUILD}")
    return value


def _scalar_attr(f: h5py.File, name: str):
    v = f.attrs.get(name)
    if isinstance(v, np.ndarray) and v.shape == ():
        v = v[()]
    return v.item() if isinstance(v, np.generic) else v


def _check_structure(path: Path, f: h5py.File) -> None:
    """Every field present, an array (not a group), with its rank, shape and dtype."""
    fmt = _scalar_attr(f, "format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode("utf-8", "replace")
    if fmt != FORMAT:
        raise DatasetError(f"{path} is not an R2 grasp dataset (format attribute {fmt!r})")
    version = _scalar_attr(f, "schema_version")
    if not isinstance(version, int | np.integer) or int(version) != SCHEMA_VERSION:
        raise DatasetError(
            f"{path} has schema version {version!r}, this drake_hiergrasp reads version "
            f"{SCHEMA_VERSION}; {REBUILD}"
        )
    missing = [k for k in REQUIRED if k not in f]
    if missing:
        raise DatasetError(f"{path} lacks the fields {missing}; it is incomplete, {REBUILD}")
    for k in REQUIRED:
        if not isinstance(f[k], h5py.Dataset):
            raise DatasetError(
                f"{path}: field '{k}' is a {type(f[k]).__name__}, not an array; {REBUILD}"
            )
    n = _scalar_attr(f, "num_records")
    if not isinstance(n, int | np.integer) or n < 0:
        raise DatasetError(f"{path}: attribute 'num_records' is {n!r}, not a count; {REBUILD}")
    n = int(n)
    color = f["color"].shape
    if len(color) != 4 or color[3] != 3 or min(color[1:3], default=0) < 1:
        raise DatasetError(f"{path}: field 'color' has shape {color}, expected (N, H, W, 3)")
    h, w = color[1:3]
    expected = {
        "color": ((n, h, w, 3), "u1"),
        "depth": ((n, h, w), "f4"),
        "label": ((n, h, w), "i2"),
        **{k: ((n, *shape), "f8") for k, shape in ARRAY_FIELDS.items()},
        "q": ((n, None), "f8"),
        "X_CF": ((n, None, 4, 4), "f8"),
        **{k: ((n,), np.dtype(t).str[1:]) for k, t in SCALAR_FIELDS.items()},
    }
    for k, (shape, dtype) in expected.items():
        ds = f[k]
        if len(ds.shape) != len(shape) or any(
            a is not None and a != b for a, b in zip(shape, ds.shape)
        ):
            want = tuple("*" if a is None else a for a in shape)
            raise DatasetError(
                f"{path}: field '{k}' has shape {ds.shape}, expected {want} "
                f"(num_records {n}); {REBUILD}"
            )
        if ds.dtype.str[1:] != dtype:
            raise DatasetError(
                f"{path}: field '{k}' has dtype {ds.dtype}, expected {np.dtype(dtype)}; {REBUILD}"
            )
    for k in STRING_FIELDS:
        ds = f[k]
        if ds.shape != (n,) or h5py.check_string_dtype(ds.dtype) is None:
            raise DatasetError(
                f"{path}: field '{k}' must be {n} strings, got shape {ds.shape} dtype "
                f"{ds.dtype}; {REBUILD}"
            )


def _check_values(ds: GraspDataset) -> None:
    """The per-record geometry, joint values and labels (small arrays, read whole)."""
    path, f = ds.path, ds.f
    n = len(ds)
    if f["q"].shape[1] != len(ds.joint_names):
        raise DatasetError(
            f"{path}: field 'q' has {f['q'].shape[1]} joints and 'joint_names' "
            f"{len(ds.joint_names)}; {REBUILD}"
        )
    if f["X_CF"].shape[1] != len(ds.hand_frames) or len(set(ds.hand_frames)) != len(ds.hand_frames):
        raise DatasetError(
            f"{path}: field 'X_CF' has {f['X_CF'].shape[1]} hand frames and 'hand_frames' "
            f"names {len(ds.hand_frames)} (distinct: {len(set(ds.hand_frames))}); {REBUILD}"
        )
    h, w = f["color"].shape[1:3]
    K, X_WC, X_WO, X_CF = (f[k][()] for k in ("K", "X_WC", "X_WO", "X_CF"))
    for i in range(n):
        where = f"{path}: record {i}"
        check_intrinsics(K[i], (h, w), f"{where}: field 'K'", DatasetError)
        check_rigid(X_WC[i], f"{where}: field 'X_WC'", DatasetError)
        check_rigid(X_WO[i], f"{where}: field 'X_WO'", DatasetError)
        for k, name in enumerate(ds.hand_frames):
            check_rigid(X_CF[i, k], f"{where}: field 'X_CF' ({name})", DatasetError)
    for k in ("p_CH", "p_CT", "p_CI", "q"):
        v = f[k][()]
        if not np.isfinite(v).all():
            bad = int(np.nonzero(~np.isfinite(v).reshape(n, -1).all(axis=1))[0][0])
            raise DatasetError(f"{path}: record {bad}: field '{k}' holds NaN or inf; {REBUILD}")
    for k, allowed in (
        ("split", ("single", "clutter", "novel")),
        ("object_type", ("cylinder", "cuboid")),
    ):
        bad = [v for v in ds._meta[k] if v not in allowed]
        if bad:
            raise DatasetError(
                f"{path}: field '{k}' holds {bad[0]!r}, not one of {allowed}; {REBUILD}"
            )


def _decode(s) -> str:
    return s.decode("utf-8") if isinstance(s, bytes) else s
