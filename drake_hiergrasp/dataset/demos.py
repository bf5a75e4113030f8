"""Real demonstrations: user frames plus grasp points (or an object pose and the grasp
rule) turned into dataset records, to mix with rendered ones in training.

A demonstration is a folder::

    color.png         8-bit colour (any image OpenCV reads)
    depth.npy         depth in metres, 0 or NaN = no return (or a 16-bit PNG, see below)
    intrinsics.json   {"fx", "fy", "cx", "cy"} (or "K")
    grasp.json        what was demonstrated (below)
    mask.png          optional: the object's pixels (non-zero, or grasp.json "mask_label")

``grasp.json`` holds ``object_type`` ("cuboid" or "cylinder"), ``object_name``, optionally
``depth_scale`` (units per metre for a PNG depth) and one of:

- ``points_C``: ``{"hand_frame": [x, y, z], "thumb_tip": [...], "index_tip": [...]}``, the
  demonstrated end effectors in the camera frame (m); R2's inverse kinematics puts its
  tips there (the hand from the hand frame's side) for the record's hand posture;
- ``object``: ``{"shape": "cuboid" | "cylinder", "size": [...], "X_CO": 4x4}``, the object's
  pose in the camera frame and its size (cuboid x, y, z; cylinder diameter, height; m). The
  dataset's grasp rule (``demonstration.grasp_targets``) gives the tips and R2's inverse
  kinematics the whole hand, exactly as for a rendered record: the object is placed, as it
  rests on the real table, in front of a simulated R2, with the real camera's view.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from drake_hiergrasp.dataset.demonstration import (
    DemonstrationSolver,
    DemonstrationTargets,
    grasp_targets,
)
from drake_hiergrasp.dataset.generate import (
    _with_object_sets,
    hand_frames_in_camera,
    r2_joint_positions,
)
from drake_hiergrasp.dataset.store import DatasetWriter, GraspRecord
from drake_hiergrasp.errors import DemoError
from drake_hiergrasp.perception.segmentation import segment_object
from drake_hiergrasp.robot.r2 import HAND_FRAME, INDEX_TIP, THUMB_TIP
from drake_hiergrasp.scene.build import _UPRIGHT_ROTATIONS, build_scene
from drake_hiergrasp.scene.objects import ObjectSpec
from drake_hiergrasp.scene.scenario import PlacedObject, load_scenario
from drake_hiergrasp.sensing.files import load_frame
from drake_hiergrasp.sensing.frame import RgbdFrame

GRASP_TYPES = ("cuboid", "cylinder")
PLACEMENTS = ((0.58, 0.20, 0.0), (0.55, 0.12, 20.0), (0.60, 0.28, -20.0), (0.50, 0.20, 35.0))
"""Where the demonstration is put in front of the simulated R2 to solve its hand: world x,
y (m) and a turn of the whole view about the vertical (deg), tried in turn until R2's
inverse kinematics reaches the grasp."""


@dataclass
class RealDemo:
    """One demonstration read from its folder."""

    folder: Path
    frame: RgbdFrame
    object_type: str
    object_name: str
    mask: np.ndarray | None
    points_C: dict[str, np.ndarray] | None = None
    shape: str | None = None
    size: list[float] | None = None
    X_CO: np.ndarray | None = None


def _vector(v, where: str) -> np.ndarray:
    a = np.asarray(v, dtype=float) if isinstance(v, list) else None
    if a is None or a.shape != (3,) or not np.isfinite(a).all():
        raise DemoError(f"{where} must be 3 finite numbers (m), got {v!r}")
    return a


def read_demo(folder: str | Path) -> RealDemo:
    """Reads and checks one demonstration folder (see the module docstring)."""
    folder = Path(folder)
    gp = folder / "grasp.json"
    if not gp.is_file():
        raise DemoError(f"{folder} has no grasp.json; see 'hiergrasp demos import --help'")
    try:
        g = json.loads(gp.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DemoError(f"{gp} is not JSON: {e}") from None
    if not isinstance(g, dict):
        raise DemoError(f"{gp} must hold a JSON object")
    t = g.get("object_type")
    if t not in GRASP_TYPES:
        raise DemoError(f"{gp}: object_type must be one of {GRASP_TYPES}, got {t!r}")
    depth = next((folder / n for n in ("depth.npy", "depth.png") if (folder / n).is_file()), None)
    if depth is None:
        raise DemoError(f"{folder} has no depth.npy or depth.png")
    scale = g.get("depth_scale")
    frame = load_frame(folder / "color.png", depth, None, folder / "intrinsics.json", scale, None)
    mask = None
    if (folder / "mask.png").is_file():
        m = cv2.imread(str(folder / "mask.png"), cv2.IMREAD_UNCHANGED)
        if m is None or m.shape[:2] != frame.depth.shape:
            raise DemoError(f"{folder / 'mask.png'} is unreadable or not the frame's size")
        m = m[..., 0] if m.ndim == 3 else m
        label = g.get("mask_label")
        mask = m == label if label is not None else m > 0
        if not mask.any():
            raise DemoError(f"{folder / 'mask.png'} has no pixel of the object")
    demo = RealDemo(folder, frame, t, str(g.get("object_name") or folder.name), mask)
    if "points_C" in g:
        pc = g["points_C"]
        if not isinstance(pc, dict):
            raise DemoError(f"{gp}: points_C must map hand_frame, thumb_tip, index_tip to points")
        demo.points_C = {
            k: _vector(pc.get(k), f"{gp}: points_C.{k}")
            for k in ("hand_frame", "thumb_tip", "index_tip")
        }
    elif "object" in g:
        o = g["object"]
        shape, size = o.get("shape"), o.get("size")
        if shape != t:
            raise DemoError(f"{gp}: object.shape must be the object_type '{t}', got {shape!r}")
        n = 3 if shape == "cuboid" else 2
        if not (
            isinstance(size, list) and len(size) == n and all(0.005 < float(s) < 0.6 for s in size)
        ):
            raise DemoError(f"{gp}: object.size must be {n} lengths in metres, got {size!r}")
        X = np.asarray(o.get("X_CO"), dtype=float)
        R = X[:3, :3] if X.shape == (4, 4) else None
        if R is None or not np.isfinite(X).all() or not np.allclose(R.T @ R, np.eye(3), atol=1e-3):
            raise DemoError(f"{gp}: object.X_CO must be a rigid 4x4 transform (m)")
        demo.shape, demo.size, demo.X_CO = shape, [float(s) for s in size], X
    else:
        raise DemoError(f"{gp} must give points_C (grasp points) or object (pose and size)")
    return demo


def _resting(R_TO: np.ndarray, shape: str) -> tuple[str, float]:
    """The axis-aligned resting pose nearest ``R_TO``: (upright axis, yaw deg)."""
    up = R_TO.T @ np.array([0.0, 0.0, 1.0])  # table up in the object frame
    if shape == "cylinder":
        names = ["+z", "-z"]
    else:
        names = list(_UPRIGHT_ROTATIONS)
    axes = {"+x": [1, 0, 0], "-x": [-1, 0, 0], "+y": [0, 1, 0], "-y": [0, -1, 0]}
    axes |= {"+z": [0, 0, 1], "-z": [0, 0, -1]}
    upright = max(names, key=lambda n: up @ np.array(axes[n], float))
    R_up = _UPRIGHT_ROTATIONS[upright].matrix()
    Rz = R_TO @ R_up.T  # a rotation about z, up to the pose's tilt
    yaw = float(np.degrees(np.arctan2(Rz[1, 0], Rz[0, 0])))
    return upright, yaw


def _points_targets(p_W: dict[str, np.ndarray], grasp_type: str):
    """Grasp targets for given tips: each tip's outward normal points away from the other
    tip, the hand comes from the side of the demonstrated hand frame."""
    p_T, p_I, p_H = p_W["thumb_tip"], p_W["index_tip"], p_W["hand_frame"]
    n_T = (p_T - p_I) / max(np.linalg.norm(p_T - p_I), 1e-6)
    side = p_H - (p_T + p_I) / 2
    side[2] = 0.0
    approach = side / max(np.linalg.norm(side), 1e-6)
    return DemonstrationTargets(grasp_type, p_T, p_I, n_T, -n_T, approach, None)


def _record(demo: RealDemo, index: int, rule=None) -> GraspRecord:
    """Solves R2's hand for a demonstration (see the module docstring): the real table
    becomes the simulated table, the demonstrated object (or the tips) is put in front
    of R2, and the real camera keeps its view of it."""
    plane_C = segment_object(demo.frame).plane_C
    for k, (x, y, turn) in enumerate(PLACEMENTS):
        solved = _solve(demo, plane_C, index, (x, y), turn, rule, seed=index * 7 + k)
        if solved is not None:
            return _finish(demo, index, *solved)
    raise DemoError(
        f"{demo.folder}: R2 cannot reach the demonstrated grasp (inverse kinematics found "
        f"no solution within its joint limits at {len(PLACEMENTS)} placements)"
    )


def _solve(demo: RealDemo, plane_C: np.ndarray, index: int, xy, turn_deg: float, rule, seed: int):
    n, d = plane_C[:3], plane_C[3]
    # The table frame T in the camera: z up the table, x the view along it (the world of
    # the simulated R2, whose head camera looks along +x), turned by turn_deg.
    x = np.array([0.0, 0.0, 1.0]) - n[2] * n
    x /= np.linalg.norm(x)
    R_CT = np.stack([x, np.cross(n, x), n], 1)
    R_WC = RotationMatrix.MakeZRotation(np.radians(turn_deg)).matrix() @ R_CT.T
    base = load_scenario("default")
    if demo.X_CO is not None:
        # Object sets are cached by their objects' names: name the object by its geometry.
        digest = hashlib.sha256(repr((demo.shape, demo.size)).encode()).hexdigest()[:12]
        spec = ObjectSpec(name=f"demo_{digest}", shape=demo.shape, size=demo.size)
        upright, yaw = _resting(R_WC @ demo.X_CO[:3, :3], demo.shape)
        placed = PlacedObject(name=spec.name, xy=list(xy), yaw_deg=yaw, upright=upright)
        scenario = dataclasses.replace(base, object_set="", objects=[placed])
        scenario = _with_object_sets(scenario, {spec.name: spec})
        anchor_C = demo.X_CO[:3, 3]
    else:
        scenario = dataclasses.replace(base, objects=[])
        anchor_C = (demo.points_C["thumb_tip"] + demo.points_C["index_tip"]) / 2
    scene = build_scene(scenario, weld_objects=True)
    diagram = scene.builder.Build()
    context = diagram.CreateDefaultContext()
    t = np.zeros(3)
    t[:2] = np.array(xy) - (R_WC @ anchor_C)[:2]
    t[2] = scene.table_top_z + d  # a point's world height = table top + its height above it
    X_WC = RigidTransform(RotationMatrix(R_WC), t)
    if demo.X_CO is not None:
        X_WO = scene.X_WO_initial[spec.name]
        targets = grasp_targets(spec, X_WO, X_WC, scene.table_top_z, rule)
    else:
        X_WO = RigidTransform(X_WC.multiply(anchor_C))
        p_W = {k: X_WC.multiply(v) for k, v in demo.points_C.items()}
        targets = _points_targets(p_W, demo.object_type)
    solution = DemonstrationSolver(scene, diagram, context, rule, seed=seed).solve(targets)
    if not solution.success:
        return None
    return scene, context, X_WC, X_WO, solution


def _finish(demo: RealDemo, index: int, scene, context, X_WC, X_WO, solution) -> GraspRecord:
    plant = scene.plant
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(pc, solution.q)
    X_CF = hand_frames_in_camera(plant, scene.r2.model, pc, X_WC)
    joint_names, q = r2_joint_positions(plant, scene.r2.model, pc)
    frame = RgbdFrame(demo.frame.color, demo.frame.depth, demo.frame.K, X_WC, _label(demo))
    # Given grasp points are what was demonstrated; R2's solved hand gives the posture.
    p = demo.points_C or {
        "hand_frame": X_CF[HAND_FRAME][:3, 3],
        "thumb_tip": X_CF[THUMB_TIP][:3, 3],
        "index_tip": X_CF[INDEX_TIP][:3, 3],
    }
    return GraspRecord(
        record_id=f"real/{demo.object_name}/{index:03d}",
        split="single",
        object_name=demo.object_name,
        object_type=demo.object_type,
        frame=frame,
        X_WO=X_WO,
        q=q,
        joint_names=joint_names,
        X_CF=X_CF,
        p_CH=np.asarray(p["hand_frame"]),
        p_CT=np.asarray(p["thumb_tip"]),
        p_CI=np.asarray(p["index_tip"]),
        object_label=1,
        lights=[],
        scene_objects=[{"name": demo.object_name, "type": demo.object_type, "real": True}],
        seed=index,
        demo_attempts=solution.attempts,
        demo_min_distance=solution.min_distance,
    )


def _label(demo: RealDemo) -> np.ndarray:
    if demo.mask is None:
        return np.zeros(demo.frame.depth.shape, np.int32)
    return demo.mask.astype(np.int32)


def import_demos(
    folders: list[str | Path], out: str | Path, overwrite: bool = False
) -> tuple[Path, list[str]]:
    """Writes the demonstrations in ``folders`` to a dataset file at ``out``. Returns the
    file and one line per demonstration left out (R2 could not reach its grasp); raises
    ``DemoError`` for a malformed folder or when none is left."""
    from tqdm import tqdm

    demos = [read_demo(f) for f in folders]
    if not demos:
        raise DemoError("no demonstration folders given")
    sizes = {d.frame.depth.shape for d in demos}
    if len(sizes) != 1:
        raise DemoError(
            f"the frames have different sizes {sorted(sizes)}; import each size into its own file"
        )
    records, skipped = [], []
    for i, d in enumerate(tqdm(demos, desc="demonstrations", unit="demo")):
        try:
            records.append(_record(d, i))
        except DemoError as e:
            skipped.append(str(e))
    if not records:
        raise DemoError(f"no demonstration could be solved: {skipped[0]}")
    joint_names, hand_frames = records[0].joint_names, list(records[0].X_CF)
    writer = DatasetWriter(
        out, {"source": "hiergrasp demos import"}, joint_names, hand_frames, sizes.pop(), overwrite
    )
    try:
        for r in records:
            writer.append(r)
    except BaseException:
        writer.abort()
        raise
    return writer.close(), skipped
