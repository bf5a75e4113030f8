"""Mutated inputs for every loader, and an independent oracle of what a valid result is.

Shared by ``tests/test_loaders_fuzz.py`` (hypothesis drives the ``random.Random`` the
mutators draw from) and ``benchmarks/fuzz_campaign.py`` (seeded ``random.Random``, one
forked process per case). A case is one loader, one mode (``bytes``: flips, truncations,
insertions, zeroed or spliced runs of the file's bytes; ``structure``: edits of its fields
with h5py, numpy or JSON/YAML: deleted fields, fields of another type, kind or shape, NaN,
inf, out-of-range numbers, perturbed matrices) and one rng. ``run_case`` writes the
mutated file, runs the loader and classifies the outcome:

- ``accepted-valid``: loaded, and the oracle finds the result valid;
- ``accepted-invalid``: loaded, and the oracle finds invalid geometry or values;
- ``rejected``: the loader raised the project's own error (``HiergraspError``);
- ``unexpected``: any other exception (``detail`` has its type and message).

The oracles do not call the project's checks: they recompute what valid means (rigid
poses within 1e-4, positive focal lengths and a principal point in the image, finite
values, indices in range, values Drake accepts).
"""

from __future__ import annotations

import copy
import json
import math
import pickle
import random
import shutil
from pathlib import Path

import numpy as np
import samples

TOL = 1e-4
JSON_VALUES = [
    None,
    True,
    0,
    -1,
    1,
    2.5,
    -3.0,
    1e9,
    -1e9,
    10**30,
    math.nan,
    math.inf,
    "",
    "abc",
    "../x",
    [],
    [1, 2],
    [[1, 2], [3]],
    {},
    {"a": 1},
]


# ---- generic mutators ---------------------------------------------------------------------


def mutate_bytes(data: bytes, rng: random.Random, start: int = 0) -> bytes:
    """One byte-level damage of ``data`` (from offset ``start`` on, when it is longer),
    drawn again (up to 20 times) while it leaves the bytes as they were (zeroing zeros)."""
    for _ in range(20):
        out = _mutate_bytes_once(data, rng, start)
        if out != data:
            break
    return out


def _mutate_bytes_once(data: bytes, rng: random.Random, start: int) -> bytes:
    b = bytearray(data)
    n = len(b)
    lo = start if n > start + 1 else 0
    kind = rng.choice(["flip", "flip", "truncate", "insert", "zero", "splice"])
    if kind == "flip":
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(lo, n)
            b[i] ^= 1 << rng.randrange(8)
    elif kind == "truncate":
        b = b[: rng.randrange(0, n)]
    elif kind == "insert":
        i = rng.randrange(lo, n + 1)
        b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))
    elif kind == "zero":
        i = rng.randrange(lo, n)
        k = min(rng.randint(1, 256), n - i)
        b[i : i + k] = bytes(k)
    else:
        i, j = rng.randrange(lo, n), rng.randrange(lo, n)
        k = min(rng.randint(1, 256), n - i, n - j)
        b[j : j + k] = b[i : i + k]
    return bytes(b)


def _paths(obj, prefix=()):
    """Every path (tuple of keys / indices) into a JSON-like tree."""
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


def _similar(value, rng: random.Random):
    """A value of the same kind, changed: a number scaled, negated or made NaN, a list
    shortened or lengthened, a string replaced."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int | float):
        whole = int(value) if math.isfinite(value) else 0
        return rng.choice([-value, value * 1000, value + 1, 0, math.nan, -1e-3, whole])
    if isinstance(value, list):
        if value and rng.random() < 0.5:
            return value[:-1]
        return [*value, rng.choice(value) if value else 0]
    if isinstance(value, str):
        return rng.choice(["", "foo", "sun", value + "x", value.upper(), "a/b", "../../x"])
    return _json_value(rng)


def _json_value(rng: random.Random):
    return copy.deepcopy(rng.choice(JSON_VALUES))  # never share the constants' lists


def mutate_tree(tree, rng: random.Random):
    """A copy of a JSON-like tree with 1-3 edits: a value replaced (by one of another type
    or a similar one), a key deleted, or a key added."""
    tree = copy.deepcopy(tree)
    for _ in range(rng.randint(1, 3)):
        paths = list(_paths(tree))
        path = rng.choice(paths[1:] if len(paths) > 1 else paths)
        if not path:
            tree = _json_value(rng)
            continue
        parent = tree
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        op = rng.random()
        if op < 0.35:
            parent[key] = _json_value(rng)
        elif op < 0.8:
            parent[key] = _similar(parent[key], rng)
        elif op < 0.9 and isinstance(parent, dict):
            del parent[key]
        elif isinstance(parent, dict):
            parent[rng.choice(["extra", "fx", "K", "type", "name"])] = _json_value(rng)
        else:
            parent.append(_json_value(rng))
    return tree


def _dump_json(tree) -> str:
    return json.dumps(tree)  # writes NaN and Infinity, as many tools do


def perturb_matrix(X: np.ndarray, rng: random.Random) -> np.ndarray:
    X = np.array(X, dtype=np.float64, copy=True)
    i, j = rng.randrange(X.shape[0]), rng.randrange(X.shape[1])
    X[i, j] += rng.choice([1e-7, 1e-5, 5e-5, 2e-4, 1e-3, 0.05, 1.0, -0.3, math.nan, math.inf])
    return X


def _oracle_rigid(X, what: str) -> str | None:
    X = np.asarray(X, dtype=np.float64)
    if X.shape != (4, 4) or not np.isfinite(X).all():
        return f"{what}: not a finite 4x4"
    R = X[:3, :3]
    if np.abs(X[3] - [0, 0, 0, 1]).max() > TOL:
        return f"{what}: bottom row {X[3]}"
    with np.errstate(all="ignore"):
        ortho, det = np.abs(R.T @ R - np.eye(3)).max(), np.linalg.det(R)
    if not (ortho <= TOL and abs(det - 1) <= TOL):
        return f"{what}: not rigid"
    return None


def _oracle_K(K, hw) -> str | None:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        return "K not finite 3x3"
    h, w = hw
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        return "focal length not positive"
    if not (-0.25 * w <= K[0, 2] <= 1.25 * w and -0.25 * h <= K[1, 2] <= 1.25 * h):
        return "principal point far outside the image"
    return None


def _oracle_frame(frame) -> str | None:
    if frame.color.dtype != np.uint8 or frame.color.ndim != 3 or frame.color.shape[2] != 3:
        return "color not HxWx3 uint8"
    d = frame.depth
    if d.shape != frame.color.shape[:2] or d.dtype.kind != "f":
        return "depth shape/dtype"
    if not (np.isnan(d) | (np.isfinite(d) & (d > 0))).all():
        return "depth holds inf or non-positive values"
    return _oracle_K(frame.K, d.shape) or _oracle_rigid(frame.X_WC.GetAsMatrix4(), "X_WC")


# ---- loaders --------------------------------------------------------------------------------


class Loader:
    """A loader under test: ``seed(folder)`` writes valid inputs, ``mutate`` damages one,
    ``load`` reads it, ``oracle`` returns None for a valid result or what is wrong."""

    name = ""
    max_seconds = 30.0

    def seed(self, folder: Path) -> dict[str, Path]:
        raise NotImplementedError

    def target(self, files: dict[str, Path], rng: random.Random) -> Path:
        return files[self.main]

    def mutate_structure(self, path: Path, rng: random.Random) -> None:
        raise NotImplementedError

    def mutate_bytes(self, path: Path, rng: random.Random) -> None:
        path.write_bytes(mutate_bytes(path.read_bytes(), rng))

    def load(self, path: Path, files: dict[str, Path]):
        raise NotImplementedError

    def oracle(self, result, path: Path, files: dict[str, Path]) -> str | None:
        return None


class DatasetLoader(Loader):
    name = "dataset (HDF5)"
    main = "dataset"

    def seed(self, folder):
        return {"dataset": samples.write_dataset(folder / "ds.h5", n=2)}

    def mutate_bytes(self, path, rng):
        super().mutate_bytes(path, rng)

    def mutate_structure(self, path, rng):
        import h5py

        from drake_hiergrasp.dataset.store import seal_dataset

        with h5py.File(path, "a") as f:
            fields = sorted(f.keys())
            op = rng.choice(["delete", "group", "scalar", "dtype", "shape", "value", "value",
                             "value", "attr", "attr", "string"])  # fmt: skip
            name = rng.choice(fields)
            if op == "delete":
                del f[name]
            elif op == "group":
                del f[name]
                f.create_group(name)
            elif op == "scalar":
                del f[name]
                f.create_dataset(name, data=rng.choice([0, 1.5, "x"]))
            elif op == "dtype":
                a = f[name][()]
                del f[name]
                if a.dtype.kind in "OSU":
                    f.create_dataset(name, data=np.zeros(len(a), np.int64))
                else:
                    f.create_dataset(name, data=a.astype(rng.choice(["f4", "f8", "i8", "u1"])))
            elif op == "shape":
                a = f[name][()]
                del f[name]
                if a.dtype.kind in "OSU":
                    a = a.astype("S")
                axis = rng.randrange(a.ndim)
                a = np.delete(a, 0, axis) if rng.random() < 0.5 else a[..., None]
                f.create_dataset(name, data=a)
            elif op == "value":
                name = rng.choice(["K", "X_WC", "X_WO", "X_CF", "p_CT", "q", "depth"])
                a = f[name][()]
                if name in ("X_WC", "X_WO", "K"):
                    i = rng.randrange(len(a))
                    a[i] = perturb_matrix(a[i], rng)
                elif name == "X_CF":
                    i, k = rng.randrange(a.shape[0]), rng.randrange(a.shape[1])
                    a[i, k] = perturb_matrix(a[i, k], rng)
                else:
                    idx = tuple(rng.randrange(s) for s in a.shape)
                    a[idx] = rng.choice([math.nan, math.inf, -1.0, 1e9, 0.0])
                f[name][...] = a
            elif op == "attr":
                key = rng.choice(["joint_names", "hand_frames", "config", "format",
                                  "schema_version", "num_records"])  # fmt: skip
                if rng.random() < 0.2:
                    del f.attrs[key]
                else:
                    v = rng.choice(["null", "[", "{}", "[1, 2]", '["a", "a", "a"]', 5, -1, 2])
                    f.attrs[key] = v
            else:
                name = rng.choice(["split", "object_type", "lights", "scene_objects"])
                f[name][rng.randrange(f[name].shape[0])] = rng.choice(
                    ["train", "", "{", "null", "[1]", "single"]
                )
        if rng.random() < 0.9:  # mostly re-sealed, so the checks past the seal are reached
            seal_dataset(path)

    def load(self, path, files):
        from drake_hiergrasp.dataset.store import GraspDataset

        with GraspDataset.open(path) as ds:
            return [ds[i] for i in range(len(ds))], list(ds.hand_frames)

    def oracle(self, result, path, files):
        records, hand_frames = result
        if len(set(hand_frames)) != len(hand_frames):
            return "duplicate hand frames"
        for r in records:
            why = _oracle_frame(r.frame) or _oracle_rigid(r.X_WO.GetAsMatrix4(), "X_WO")
            for n, X in r.X_CF.items():
                why = why or _oracle_rigid(X, f"X_CF {n}")
            for v in (r.p_CH, r.p_CT, r.p_CI, r.q):
                if not np.isfinite(v).all():
                    why = why or "positions or joints not finite"
            if r.split not in ("single", "clutter", "novel"):
                why = why or f"split {r.split}"
            if why:
                return why
        return None


class DatasetResealedBytes(DatasetLoader):
    """Byte damage *before* the seal was written (outside the threat model the seal
    addresses: it measures how h5py itself copes with corrupt files)."""

    name = "dataset (HDF5), metadata bytes damaged then re-sealed"
    max_seconds = 90.0  # the open guard gives up after 30 s

    def seed(self, folder):
        return {"dataset": samples.write_dataset(folder / "ds.h5", n=18)}

    def mutate_bytes(self, path, rng):
        """Damage in the first 64 KB after the user block: the superblock, the root group,
        the object headers and chunk indexes (where h5py can spin)."""
        from drake_hiergrasp.dataset.store import USERBLOCK, seal_dataset

        data = path.read_bytes()
        cut = USERBLOCK + 65536
        path.write_bytes(mutate_bytes(data[:cut], rng, start=USERBLOCK) + data[cut:])
        if path.stat().st_size >= USERBLOCK:
            seal_dataset(path)


class ModelLoader(Loader):
    name = "model (.npz + JSON)"
    main = "model"

    def seed(self, folder):
        return {"model": samples.write_model(folder / "m.npz")}

    def mutate_structure(self, path, rng):
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays.pop("meta")))
        if rng.random() < 0.5:
            meta = mutate_tree(meta, rng)
        else:
            key = rng.choice(sorted(arrays))
            a = arrays[key]
            op = rng.choice(["dtype", "nan", "inf", "big", "shape", "delete"])
            if op == "dtype":
                arrays[key] = np.nan_to_num(a).astype(rng.choice(["f4", "i8", "u1", "c16"]))
            elif op in ("nan", "inf", "big"):
                a = a.copy()
                idx = tuple(rng.randrange(s) for s in a.shape)
                a[idx] = {"nan": math.nan, "inf": math.inf, "big": 50.0}[op]
                arrays[key] = a
            elif op == "shape":
                arrays[key] = a[..., :-1] if a.ndim and a.shape[-1] > 1 else a[None]
            else:
                del arrays[key]
        with open(path, "wb") as fh:
            np.savez_compressed(fh, meta=np.array(_dump_json(meta)), **arrays)

    def load(self, path, files):
        from drake_hiergrasp.features.model_io import load_model

        return load_model(path)

    def oracle(self, m, path, files):
        from drake_hiergrasp.features.model_io import STAGE_CHANNELS
        from drake_hiergrasp.robot.r2 import HAND_JOINTS

        if m.object_type not in ("cylinder", "cuboid"):
            return f"object_type {m.object_type}"
        ch = STAGE_CHANNELS.get(m.backbone)
        if ch is None or any(r not in ch for r in m.roles):
            return "unknown backbone or roles"
        n = {3: ch[m.roles[0]], 4: ch[m.roles[1]], 5: ch[m.roles[2]]}
        for e, em in m.effectors.items():
            o, v = np.asarray(em.offsets_T), np.asarray(em.variance)
            if o.dtype.kind != "f" or v.dtype.kind != "f":
                return f"{e}: dtype"
            if o.shape[0] != len(em.features) or o.ndim != 3 or o.shape[2] != 3:
                return f"{e}: offsets shape"
            if np.isinf(o).any() or np.nanmax(np.abs(o), initial=0) > 1.0:
                return f"{e}: offsets inf or > 1 m"
            if len(em.features) and np.isnan(o).all(axis=(1, 2)).any():
                return f"{e}: a feature never located"
            if v.shape != (len(em.features),) or not np.isfinite(v).all() or (v < 0).any():
                return f"{e}: variance"
            for f in em.features:
                if len(f) == 2 and f[0] < 0:
                    if not (-f[0] in (3, 4, 5) and 0 <= f[1] < n[-f[0]]):
                        return f"{e}: filter {f}"
                elif not (1 <= len(f) <= 3 and all(0 <= x < n[5 - j] for j, x in enumerate(f))):
                    return f"{e}: filter {f}"
        if m.posture is not None:
            R = np.asarray(m.posture.R_GH)
            X = np.eye(4)
            X[:3, :3] = R
            if R.shape != (3, 3) or _oracle_rigid(X, "R_GH"):
                return "posture not a rotation"
            if np.asarray(m.posture.q_hand).shape != (len(HAND_JOINTS),):
                return "posture joints"
            if not np.isfinite(m.posture.q_hand).all():
                return "posture joints not finite"
        cfg = m.config
        if not (cfg.n5 >= 1 and cfg.n4 >= 1 and cfg.n3 >= 1 and cfg.n >= 1 and cfg.eps > 0):
            return "config"
        return None


class FrameLoader(Loader):
    """``load_frame`` with one of its files mutated (``main``)."""

    def seed(self, folder):
        return samples.write_frame_files(folder)

    def load(self, path, files):
        from drake_hiergrasp.sensing.files import load_frame

        f = dict(files)
        f[self.main] = path
        depth = f["depth16"] if self.main == "depth16" else f["depth"]
        scale = 1000 if self.main == "depth16" else None
        pose = f[self.main] if self.main.startswith("pose") else f["pose_json"]
        return load_frame(f["color"], depth, None, f["intrinsics"], scale, pose)

    def oracle(self, frame, path, files):
        return _oracle_frame(frame)


class DepthLoader(FrameLoader):
    name = "depth (.npy, 16-bit PNG)"
    main = "depth"

    def target(self, files, rng):
        self.main = rng.choice(["depth", "depth16"])
        return files[self.main]

    def mutate_structure(self, path, rng):
        import cv2

        if path.suffix == ".png":
            d = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH)
            op = rng.choice(["8bit", "3ch", "zeros", "crop", "m"])
            if op == "8bit":
                d = (d // 256).astype(np.uint8)
            elif op == "3ch":
                d = np.dstack([d] * 3)
            elif op == "zeros":
                d = np.zeros_like(d)
            elif op == "crop":
                d = d[:-1]
            else:
                d = (d // 1000).astype(np.uint16)  # metres in a 16-bit PNG
            cv2.imwrite(str(path), d)
            return
        d = np.load(path)
        op = rng.choice(["dtype", "value", "shape", "mm", "empty", "all_nan", "3d", "bool"])
        if op == "dtype":
            d = d.astype(rng.choice(["f2", "f8", "i4", "u2", "c8"]))
        elif op == "value":
            d = d.copy()
            d[rng.randrange(d.shape[0]), rng.randrange(d.shape[1])] = rng.choice(
                [math.nan, math.inf, -math.inf, -1.0, 0.0, 1e30]
            )
        elif op == "shape":
            d = d[:, :-1] if rng.random() < 0.5 else d.ravel()
        elif op == "mm":
            d = d * 1000
        elif op == "empty":
            d = np.zeros((0, 0), np.float32)
        elif op == "all_nan":
            d = np.full_like(d, math.nan)
        elif op == "3d":
            d = np.dstack([d, d])
        else:
            d = d > 0.7
        np.save(path, d)


class ColorLoader(FrameLoader):
    name = "color (PNG)"
    main = "color"

    def mutate_structure(self, path, rng):
        import cv2

        c = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        op = rng.choice(["gray", "rgba", "16bit", "crop", "tiny"])
        if op == "gray":
            c = c[:, :, 0]
        elif op == "rgba":
            c = np.dstack([c, c[:, :, :1]])
        elif op == "16bit":
            c = c.astype(np.uint16) * 256
        elif op == "crop":
            c = c[:, :-3]
        else:
            c = c[:1, :1]
        cv2.imwrite(str(path), c)


class IntrinsicsLoader(FrameLoader):
    name = "intrinsics (JSON)"
    main = "intrinsics"

    def mutate_structure(self, path, rng):
        data = json.loads(path.read_text())
        if rng.random() < 0.3:  # the other spellings
            K = samples.K_matrix()
            data = (
                {"K": K.tolist()}
                if rng.random() < 0.5
                else {"_fx": K[0, 0], "_fy": K[1, 1], "_cx": K[0, 2], "_cy": K[1, 2]}
            )
        path.write_text(_dump_json(mutate_tree(data, rng)))


class PoseLoader(FrameLoader):
    name = "camera pose (JSON, .npy, .tf)"
    main = "pose_json"

    def target(self, files, rng):
        self.main = rng.choice(["pose_json", "pose_npy", "pose_tf"])
        return files[self.main]

    def mutate_structure(self, path, rng):
        if path.suffix == ".npy":
            X = np.load(path)
            if rng.random() < 0.7:
                X = perturb_matrix(X, rng)
            else:
                X = rng.choice([X[:3], X.astype(np.complex64), X.ravel(), X.astype("U8")])
            np.save(path, X)
        elif path.suffix == ".tf":
            lines = path.read_text().splitlines()
            op = rng.choice(["matrix", "matrix", "drop", "dup", "token"])
            if op == "matrix":
                X = np.eye(4)
                X[:3, 3] = [float(v) for v in lines[2].split()]
                X[:3, :3] = [[float(v) for v in ln.split()] for ln in lines[3:6]]
                X = perturb_matrix(X, rng)
                lines[2] = " ".join(repr(float(v)) for v in X[:3, 3])
                lines[3:6] = [" ".join(repr(float(v)) for v in row) for row in X[:3, :3]]
            elif op == "drop":
                del lines[rng.randrange(len(lines))]
            elif op == "dup":
                lines.insert(rng.randrange(len(lines)), rng.choice(lines))
            else:
                i = rng.randrange(2, len(lines))
                toks = lines[i].split()
                toks[rng.randrange(len(toks))] = rng.choice(["nan", "x", "1e400", "", "0 0"])
                lines[i] = " ".join(toks)
            path.write_text("\n".join(lines) + "\n")
        else:
            data = json.loads(path.read_text())
            if rng.random() < 0.6:
                data["X_WC"] = perturb_matrix(data["X_WC"], rng).tolist()
            else:
                data = mutate_tree(data, rng)
            path.write_text(_dump_json(data))

    def oracle(self, frame, path, files):
        why = _oracle_frame(frame)
        if why:
            return why
        X = _independent_pose(path)  # what the file says, read without the project's code
        if X is None:
            return "accepted a pose file an independent reader cannot parse"
        why = _oracle_rigid(X, "pose in the file")
        if why:
            return why
        if np.abs(X - frame.X_WC.GetAsMatrix4()).max() > 1e-3:
            return "the loaded pose differs from the file's"
        return None


def _independent_pose(path: Path):
    try:
        if path.suffix == ".npy":
            return np.asarray(np.load(path, allow_pickle=False), dtype=np.float64)
        if path.suffix == ".tf":
            rows = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
            if len(rows) != 6:
                return None
            X = np.eye(4)
            X[:3, 3] = [float(v) for v in rows[2]]
            X[:3, :3] = [[float(v) for v in r] for r in rows[3:6]]
            return X
        return np.asarray(json.loads(path.read_text())["X_WC"], dtype=np.float64)
    except Exception:
        return None


def _scenario_seed() -> dict:
    """The default scenario with the fields that matter written out."""
    return {
        "object_set": "training",
        "objects": [{"name": "redtea_box", "xy": [0.6, 0.2], "yaw_deg": 10.0, "upright": "+z"}],
        "table": {"center_xy": [0.7, 0.15], "size": [0.7, 1.0, 0.04], "friction": 0.8,
                  "height_below_camera": 0.7, "working_area": [0.5, 0.66, 0.06, 0.34]},
        "lights": [{"type": "directional", "color": {"rgba": [1.0, 0.98, 0.95, 1.0]},
                    "intensity": 0.8, "direction": [0.0, 0.0, 1.0], "frame": "camera"}],
        "plant_config": {"time_step": 0.002, "contact_model": "hydroelastic_with_fallback",
                         "discrete_contact_approximation": "sap"},
        "camera": {"width": 640, "height": 480, "z_near": 0.1, "z_far": 5.0},
        "seed": 0,
    }  # fmt: skip


class ScenarioLoader(Loader):
    name = "scenario (YAML)"
    main = "scenario"

    def seed(self, folder):
        import yaml

        path = folder / "s.scenario.yaml"
        path.write_text(yaml.safe_dump(_scenario_seed()))
        return {"scenario": path}

    def mutate_structure(self, path, rng):
        import yaml

        path.write_text(yaml.safe_dump(mutate_tree(yaml.safe_load(path.read_text()), rng)))

    def load(self, path, files):
        from drake_hiergrasp.scene.scenario import load_scenario

        return load_scenario(path)

    def oracle(self, s, path, files):
        from pydrake.multibody.plant import AddMultibodyPlant
        from pydrake.systems.framework import DiagramBuilder

        try:  # what Drake itself will do with it later
            AddMultibodyPlant(s.plant_config, DiagramBuilder())
            s.camera.MakeCameras()
        except Exception as e:
            return f"Drake rejects it: {type(e).__name__}"
        t = s.table
        if not (0.05 <= t.friction <= 2 and all(v > 0 for v in t.size)):
            return "table"
        lo = np.array(t.center_xy) - np.array(t.size[:2]) / 2
        hi = np.array(t.center_xy) + np.array(t.size[:2]) / 2
        for o in s.objects:
            if not (
                np.isfinite(o.xy).all() and (lo <= o.xy).all() and (np.array(o.xy) <= hi).all()
            ):
                return "object off the table"
            if "/" in o.name or ".." in o.name or not o.name:
                return "object name is a path"
        for light in s.lights:
            if light.type not in ("point", "spot", "directional"):
                return "light type"
            if light.frame not in ("world", "camera") or not light.intensity >= 0:
                return "light"
        return None


class ObjectSetLoader(Loader):
    name = "object set (YAML)"
    main = "objects"

    def seed(self, folder):
        from drake_hiergrasp.paths import MODELS_DIR

        path = folder / "objects.yaml"
        shutil.copy(MODELS_DIR / "objects" / "training.yaml", path)
        return {"objects": path}

    def mutate_structure(self, path, rng):
        import yaml

        path.write_text(yaml.safe_dump(mutate_tree(yaml.safe_load(path.read_text()), rng)))

    def load(self, path, files):
        from drake_hiergrasp.scene.objects import load_object_set

        return load_object_set(str(path))

    def oracle(self, specs, path, files):
        from drake_hiergrasp.scene.objects import _collision_shape, _unit_inertia

        for name, s in specs.items():
            if not name or "/" in name or "\\" in name or ".." in name:
                return "name is a path"
            n = {"cuboid": 3, "cylinder": 2, "sphere": 1, "ellipsoid": 3}.get(s.shape)
            if n is None or len(s.size) != n or not all(0.005 < v <= 0.6 for v in s.size):
                return "shape or size"
            if not (0.001 <= s.mass <= 20 and 0.05 <= s.friction <= 2):
                return "mass or friction"
            try:
                _collision_shape(s)
                _unit_inertia(s)
            except Exception as e:
                return f"Drake rejects it: {type(e).__name__}"
        return None


class WeightsLoader(Loader):
    name = "weights (numpy-only pickle)"
    main = "weights"
    max_seconds = 60.0

    def seed(self, folder):
        from drake_hiergrasp.perception.backbones import squeezenet_weights_path

        path = folder / "w.pkl"
        shutil.copy(squeezenet_weights_path(), path)
        return {"weights": path}

    def mutate_structure(self, path, rng):
        from drake_hiergrasp.perception.backbones import load_numpy_pickle

        w = load_numpy_pickle(path)
        key = rng.choice(sorted(w))
        op = rng.choice(["nan", "inf", "dtype", "shape", "delete", "notpair", "bias"])
        kernel, bias = w[key]
        if op in ("nan", "inf"):
            kernel = kernel.copy()
            kernel.flat[rng.randrange(kernel.size)] = math.nan if op == "nan" else math.inf
            w[key] = [kernel, bias]
        elif op == "dtype":
            w[key] = [kernel.astype(rng.choice(["f8", "i4", "f2"])), bias]
        elif op == "shape":
            w[key] = [kernel[..., :-1], bias]
        elif op == "delete":
            del w[key]
        elif op == "notpair":
            w[key] = rng.choice([kernel, [kernel], "x", None])
        else:
            w[key] = [kernel, bias[:-1]]
        path.write_bytes(pickle.dumps(w))  # the weights' own (third-party) format

    def load(self, path, files):
        from drake_hiergrasp.perception.backbones import SqueezeNet11

        return SqueezeNet11(weights=path)

    def oracle(self, net, path, files):
        import torch

        for name, p in net.named_parameters():
            if not bool(torch.isfinite(p).all()):
                return f"{name} not finite"
        return None


LOADERS = {
    "dataset": DatasetLoader,
    "model": ModelLoader,
    "depth": DepthLoader,
    "color": ColorLoader,
    "intrinsics": IntrinsicsLoader,
    "pose": PoseLoader,
    "scenario": ScenarioLoader,
    "object_set": ObjectSetLoader,
    "weights": WeightsLoader,
}


def run_case(loader: Loader, files: dict[str, Path], work: Path, mode: str, rng) -> tuple:
    """Mutates a copy of one of ``files`` in ``work``, loads it, classifies the outcome:
    returns ``(outcome, detail)``."""
    from drake_hiergrasp.errors import HiergraspError

    src = loader.target(files, rng)
    path = work / src.name
    shutil.copy(src, path)
    if mode == "bytes":
        loader.mutate_bytes(path, rng)
    else:
        loader.mutate_structure(path, rng)
    try:
        result = loader.load(path, files)
    except HiergraspError as e:
        return "rejected", str(e).splitlines()[0] if str(e) else type(e).__name__
    except Exception as e:
        return "unexpected", f"{type(e).__name__}: {str(e)[:200]}"
    why = loader.oracle(result, path, files)
    return ("accepted-invalid", why) if why else ("accepted-valid", "")
