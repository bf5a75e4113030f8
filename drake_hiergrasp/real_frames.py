"""The real-frame benchmark: grasp points on real RGB-D table tops, judged without a robot.

The frames are the ``real_tabletop`` set beside the repository (``../shared/``; several of
its sources are licensed for non-commercial research only, so they are read from there and
never copied in). Each frame folder holds ``color.png``, ``depth.npy`` (metres, 0 = no
return) and ``intrinsics.json``; some also ``mask.png`` + ``labels.json`` (per-object masks
with a type) and ``poses.json`` (estimated object poses with their extents). Frames without
masks are marked by hand as pixel boxes in ``drake_hiergrasp/experiments/real_frames_targets.json``.

Every cuboid and cylinder standing on the table is a target. A target's grasp is judged by
``plausibility`` (tips near the observed surface on opposite sides, hand outside object and
table); where a pose exists, the ground truth is the dataset's grasp rule
(``dataset.demonstration.grasp_targets``) applied to the object's box or cylinder, and the
tips' errors are measured.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from drake_hiergrasp.dataset.demonstration import grasp_targets
from drake_hiergrasp.errors import FrameError
from drake_hiergrasp.features.contact import DEFAULT_CONTACT, ContactConfig
from drake_hiergrasp.features.plausibility import Plausibility, plausibility
from drake_hiergrasp.features.selection import grasp_in_scene
from drake_hiergrasp.perception.segmentation import Target, segment_object
from drake_hiergrasp.scene.objects import ObjectSpec
from drake_hiergrasp.sensing.files import load_frame
from drake_hiergrasp.sensing.frame import RgbdFrame

GRASP_TYPES = ("cuboid", "cylinder")


@dataclass
class RealTarget:
    """One cuboid or cylinder to grasp in a real frame."""

    source: str
    frame: str
    name: str
    object_type: str
    mask: np.ndarray | None = None
    """(H, W) bool object mask (sources with masks)."""
    box: tuple[int, int, int, int] | None = None
    """(u0, v0, u1, v1) hand-marked box (sources without masks)."""
    X_CO: np.ndarray | None = None
    """4x4 estimated object pose in the camera frame, where one exists."""
    extents: np.ndarray | None = None
    """Full box size along the object's model axes (m), with ``X_CO``."""

    @property
    def key(self) -> str:
        return f"{self.source}/{self.frame}/{self.name}"

    def target(self) -> Target:
        return Target(mask=self.mask) if self.mask is not None else Target(roi=self.box)


def frame_dirs(root: Path) -> list[Path]:
    """Every frame folder of the set, sorted (``<source>/<frame>/color.png``)."""
    return sorted(p.parent for p in Path(root).glob("*/*/color.png"))


def read_real_frame(folder: Path) -> RgbdFrame:
    return load_frame(folder / "color.png", folder / "depth.npy", None, folder / "intrinsics.json")


def real_targets(root: Path, marked: dict) -> list[RealTarget]:
    """The cuboid and cylinder targets on the table in every frame: from masks and labels
    where they exist, else from ``marked`` (the hand-marked boxes' ``frames`` mapping)."""
    out = []
    for folder in frame_dirs(root):
        source, frame = folder.parent.name, folder.name
        poses = {}
        if (folder / "poses.json").is_file():
            for p in json.loads((folder / "poses.json").read_text()):
                poses[int(p["label"])] = np.array(p["T_cam_obj"], float)
        if (folder / "mask.png").is_file():
            labels = json.loads((folder / "labels.json").read_text())
            mask = cv2.imread(str(folder / "mask.png"), cv2.IMREAD_UNCHANGED)
            for value, lab in labels.items():
                if lab["type"] not in GRASP_TYPES or "held in" in lab["name"]:
                    continue
                m = mask == int(value)
                if m.sum() < 50:
                    continue
                ext = lab.get("model_extents_m")
                out.append(
                    RealTarget(
                        source,
                        frame,
                        lab["name"],
                        lab["type"],
                        mask=m,
                        X_CO=poses.get(int(value)),
                        extents=np.array(ext, float) if ext is not None else None,
                    )
                )
        else:
            for t in marked.get(f"{source}/{frame}", []):
                if t["type"] not in GRASP_TYPES or not t.get("on_table", True) or t.get("flat"):
                    continue
                out.append(RealTarget(source, frame, t["name"], t["type"], box=tuple(t["box"])))
    return out


def table_world(plane_C: np.ndarray, X_CO: np.ndarray) -> RigidTransform:
    """X_WC of a world frame on the table plane (z up its normal, origin under the
    object), x along the camera's view projected on the table."""
    n = plane_C[:3] / np.linalg.norm(plane_C[:3])
    c = X_CO[:3, 3]
    o = c - (c @ n + plane_C[3]) * n
    view = np.array([0.0, 0.0, 1.0])
    x = view - (view @ n) * n
    x /= np.linalg.norm(x)
    R_CW = np.stack([x, np.cross(n, x), n], 1)
    return RigidTransform(RotationMatrix(R_CW), o).inverse()


def pose_ground_truth(t: RealTarget, plane_C: np.ndarray) -> dict[str, np.ndarray] | None:
    """The grasp rule's thumb and index tips (camera frame) for a target with a pose."""
    if t.X_CO is None or t.extents is None:
        return None
    X_WC = table_world(plane_C, t.X_CO)
    X_WO = X_WC @ RigidTransform(t.X_CO)
    R = X_WO.rotation().matrix()
    ext = np.asarray(t.extents, float)
    if t.object_type == "cylinder":
        # The axis is the model axis nearest the table's normal; the diameter the smaller
        # of the other two extents (a mug's handle widens one of them).
        a = int(np.argmax(np.abs(R[2, :])))
        b, c = [i for i in range(3) if i != a]
        R = R[:, [b, c, a]]
        if np.linalg.det(R) < 0:
            R[:, 0] = -R[:, 0]
        spec = ObjectSpec(name=t.name, shape="cylinder", size=[min(ext[b], ext[c]), ext[a]])
    else:
        spec = ObjectSpec(name=t.name, shape="cuboid", size=list(ext))
    X_WO = RigidTransform(RotationMatrix(R), X_WO.translation())
    g = grasp_targets(spec, X_WO, X_WC, 0.0)
    X_CW = X_WC.inverse()
    return {"thumb_tip": X_CW.multiply(g.p_WT), "index_tip": X_CW.multiply(g.p_WI)}


@dataclass
class TargetResult:
    """What the benchmark found for one target."""

    key: str
    source: str
    object_type: str
    grasp: bool = False
    reason: str = ""
    points_C: dict[str, list[float]] = field(default_factory=dict)
    plausible: bool = False
    plausibility: dict = field(default_factory=dict)
    tip_error_cm: dict[str, float] | None = None
    chosen_type: str | None = None
    """The type the conv-5 scores chose when both models were offered."""
    type_scores: dict[str, float] = field(default_factory=dict)
    below_table: bool = False
    crashed: str | None = None
    resolution_shift_cm: float | None = None
    """Largest tip/hand shift between the frame and the same frame at half resolution."""
    contact_shift_cm: float = 0.0
    """How far the grasp was slid onto the observed surface (``features.contact``)."""


def downscale(frame: RgbdFrame, factor: int = 2) -> RgbdFrame:
    """The same view at 1/factor resolution, as a lower-resolution camera would see it:
    colour bilinear, depth the median of each factor x factor block (missing where most of
    it is missing); deliberately not the perceiver's own resampling."""
    h, w = frame.depth.shape
    size = (w // factor, h // factor)
    color = cv2.resize(frame.color, size, interpolation=cv2.INTER_LINEAR)
    blocks = frame.depth[: size[1] * factor, : size[0] * factor].astype(np.float32)
    blocks = np.where(blocks > 0, blocks, np.nan).reshape(size[1], factor, size[0], factor)
    blocks = blocks.transpose(0, 2, 1, 3).reshape(size[1], size[0], factor * factor)
    with warnings.catch_warnings():  # all-missing blocks: NaN, as meant
        warnings.simplefilter("ignore", RuntimeWarning)
        depth = np.nanmedian(blocks, axis=2)
    depth = np.where(np.isnan(blocks).sum(2) > factor * factor // 2, np.nan, depth)
    K = frame.K.copy()
    K[:2] /= factor
    K[0, 2] = (frame.K[0, 2] + 0.5) / factor - 0.5
    K[1, 2] = (frame.K[1, 2] + 0.5) / factor - 0.5
    return RgbdFrame(color, np.ascontiguousarray(depth), K, frame.X_WC)


def evaluate_target(
    t: RealTarget,
    frame: RgbdFrame,
    models: dict,
    backbone,
    resolution_check: bool = False,
    contact: ContactConfig | None = DEFAULT_CONTACT,
) -> TargetResult:
    """Grasps ``t`` with the model of its type (``contact``: then slid onto the observed
    surface, ``grasp_in_scene``), judges it, and asks both models which type it is."""
    res = TargetResult(t.key, t.source, t.object_type)
    model = models[t.object_type]
    try:
        sg = grasp_in_scene([model], backbone, frame, t.target(), contact=contact)
    except FrameError as e:
        res.reason = str(e)
        return res
    if len(models) > 1:
        both = grasp_in_scene(list(models.values()), backbone, frame, t.target())
        res.chosen_type = both.choice.object_type
        res.type_scores = both.choice.scores[0]
    if sg.prediction is None:
        res.reason = sg.reason or ""
        return res
    pts = sg.prediction.points_C
    res.grasp = True
    res.contact_shift_cm = 100 * sg.shift
    res.points_C = {k: v.tolist() for k, v in pts.items()}
    plane = sg.segmentation.plane_C
    res.below_table = any(float(pts[k] @ plane[:3] + plane[3]) < -0.005 for k in pts)
    f = sg.frame
    judged: Plausibility = plausibility(pts, f.depth, f.K, sg.object_mask, plane)
    res.plausible = judged.plausible
    res.plausibility = {
        "reasons": judged.reasons,
        "tip_surface_cm": judged.tip_surface_cm,
        "through_object": judged.through_object,
        "hand_outside": judged.hand_outside,
    }
    gt = pose_ground_truth(t, plane)
    if gt is not None:
        res.tip_error_cm = {k: 100 * float(np.linalg.norm(pts[k] - gt[k])) for k in gt}
    if resolution_check:
        small = downscale(frame)
        st = t.target()
        if st.mask is not None:
            st = Target(mask=st.mask[1::2, 1::2][: small.depth.shape[0], : small.depth.shape[1]])
        else:
            st = Target(roi=tuple(int(round(x / 2)) for x in st.roi))
        try:
            s2 = grasp_in_scene([model], backbone, small, st, contact=contact)
            if s2.prediction is not None:
                p2 = s2.prediction.points_C
                res.resolution_shift_cm = 100 * max(
                    float(np.linalg.norm(pts[k] - p2[k])) for k in pts
                )
        except FrameError:
            pass
    return res


def write_pose_demos(targets: list[RealTarget], root: Path, out: Path) -> list[Path]:
    """Demonstration folders (``dataset/demos.py``'s format) for the targets that have an
    estimated pose: the frame's files, the target's mask and a grasp.json with the posed
    box or cylinder (its axis the model axis nearest the table's normal). For a temporary
    folder: the frames' licences forbid copying them into the repository."""
    import shutil

    out.mkdir(parents=True, exist_ok=True)
    folders = []
    for k, t in enumerate(t for t in targets if t.X_CO is not None and t.extents is not None):
        src = Path(root) / t.source / t.frame
        d = out / f"{k:03d}_{t.source}_{t.frame}"
        d.mkdir(exist_ok=True)
        for name in ("color.png", "depth.npy", "intrinsics.json"):
            shutil.copyfile(src / name, d / name)
        cv2.imwrite(str(d / "mask.png"), t.mask.astype(np.uint8) * 255)
        X = np.array(t.X_CO, float)
        ext = [float(e) for e in t.extents]
        if t.object_type == "cylinder":
            up = segment_object(read_real_frame(src), target=t.target()).up_C
            a = int(np.argmax(np.abs(X[:3, :3].T @ up)))
            b, c = [i for i in range(3) if i != a]
            R = X[:3, :3][:, [b, c, a]]
            if np.linalg.det(R) < 0:
                R[:, 0] = -R[:, 0]
            X[:3, :3] = R
            size = [min(ext[b], ext[c]), ext[a]]
        else:
            size = ext
        grasp = {
            "object_type": t.object_type,
            "object_name": t.name,
            "object": {"shape": t.object_type, "size": size, "X_CO": X.tolist()},
        }
        (d / "grasp.json").write_text(json.dumps(grasp, indent=1) + "\n")
        folders.append(d)
    return folders


DEV_SOURCES = ("graspnet6dof_demo", "m2t2_real")
"""The sources anything may be tuned on; the others are held out."""
HELD_OUT = ("deepim_demo", "uoc_demo", "osd_uoais")


def run_benchmark(
    targets: list[RealTarget],
    models: dict,
    backbone,
    root: Path,
    pictures: Path | None = None,
    contact: ContactConfig | None = DEFAULT_CONTACT,
) -> list[dict]:
    """Evaluates every target (one row each, ``TargetResult`` fields plus ``held_out``);
    with ``pictures``, one PNG per frame with its grasps drawn. A target whose evaluation
    raises is recorded as a crash, with the exception, not skipped."""
    from tqdm import tqdm

    rows = []
    for key, ts in tqdm(by_frame(targets).items(), desc="real frames", unit="frame"):
        frame_rows = evaluate_frame(key, ts, models, backbone, root, contact)
        rows.extend(frame_rows)
        if pictures is not None:
            draw_frame_rows(pictures, root, key, frame_rows)
    return rows


def by_frame(targets: list[RealTarget]) -> dict[str, list[RealTarget]]:
    """The targets grouped by frame (``"<source>/<frame>"``), in order."""
    out: dict[str, list[RealTarget]] = {}
    for t in targets:
        out.setdefault(f"{t.source}/{t.frame}", []).append(t)
    return out


def evaluate_frame(
    key: str,
    targets: list[RealTarget],
    models: dict,
    backbone,
    root: Path,
    contact: ContactConfig | None = DEFAULT_CONTACT,
) -> list[dict]:
    """``run_benchmark``'s rows of one frame (``"<source>/<frame>"`` under ``root``)."""
    import traceback

    frame = read_real_frame(Path(root) / key)
    rows = []
    for t in targets:
        try:
            big = frame.depth.shape[1] >= 1280
            r = evaluate_target(t, frame, models, backbone, big, contact).__dict__
        except Exception as e:  # a crash is a result to report, not to hide
            r = TargetResult(t.key, t.source, t.object_type).__dict__
            r["crashed"] = f"{type(e).__name__}: {e}"
            traceback.print_exc()
        r["held_out"] = t.source in HELD_OUT
        rows.append(r)
    return rows


def draw_frame_rows(pictures: Path, root: Path, key: str, rows: list[dict]) -> Path:
    """The picture of one frame's grasps, ``pictures/<source>_<frame>.png``."""
    pictures.mkdir(parents=True, exist_ok=True)
    frame = read_real_frame(Path(root) / key)
    return draw_frame(pictures / f"{key.replace('/', '_')}.png", frame, rows)


def summarize(rows: list[dict]) -> dict:
    """The benchmark's figures: plausible fractions overall (``plausible.<type>``), held
    out, per source; tip errors where poses exist; grasps below the table; crashes; how
    often the conv-5 scores chose the right type; the half-resolution shifts."""

    def rate(sel):
        return float(np.mean([r["plausible"] for r in sel])) if sel else float("nan")

    by_type = {t: [r for r in rows if r["object_type"] == t] for t in GRASP_TYPES}
    sources = sorted({r["source"] for r in rows})
    errs = [r["tip_error_cm"] for r in rows if r.get("tip_error_cm")]
    typed = [r for r in rows if r.get("chosen_type")]
    shifts = [r["resolution_shift_cm"] for r in rows if r.get("resolution_shift_cm") is not None]
    return {
        "plausible": {t: rate(by_type[t]) for t in GRASP_TYPES},
        "plausible_held_out": {
            t: rate([r for r in by_type[t] if r["held_out"]]) for t in GRASP_TYPES
        },
        "per_source": {
            s: {
                t: {
                    "targets": len([r for r in by_type[t] if r["source"] == s]),
                    "plausible": rate([r for r in by_type[t] if r["source"] == s]),
                    "grasps": sum(r["grasp"] for r in by_type[t] if r["source"] == s),
                }
                for t in GRASP_TYPES
            }
            for s in sources
        },
        "mean_tip_error_cm": float(np.mean([np.mean(list(e.values())) for e in errs]))
        if errs
        else None,
        "posed_targets": len([r for r in rows if r["source"] == "deepim_demo"]),
        "posed_with_grasp": len(errs),
        "below_table": sum(bool(r.get("below_table")) for r in rows),
        "crashes": sum(bool(r.get("crashed")) for r in rows),
        "type_choice_correct": float(np.mean([r["chosen_type"] == r["object_type"] for r in typed]))
        if typed
        else None,
        "resolution_shift_cm": {
            "median": float(np.median(shifts)) if shifts else None,
            "max": float(np.max(shifts)) if shifts else None,
            "n": len(shifts),
        },
        "dev_sources": list(DEV_SOURCES),
        "held_out_sources": list(HELD_OUT),
        "targets": rows,
    }


def draw_frame(path: Path, frame: RgbdFrame, rows: list[dict]) -> Path:
    """The frame with each grasp's thumb (red), index (cyan) and hand (yellow) drawn, the
    thumb-index segment green when plausible, magenta when not."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    K = frame.K
    fig, ax = plt.subplots(figsize=(8, 8 * frame.color.shape[0] / frame.color.shape[1]))
    ax.imshow(frame.color)
    ax.set_axis_off()
    colors = {"hand_frame": "yellow", "thumb_tip": "red", "index_tip": "cyan"}
    for r in rows:
        if not r["grasp"]:
            continue
        uv = {}
        for k, p in r["points_C"].items():
            p = np.asarray(p)
            uv[k] = (K[0, 0] * p[0] / p[2] + K[0, 2], K[1, 1] * p[1] / p[2] + K[1, 2])
            ax.plot(*uv[k], "o", color=colors[k], ms=6, mec="k")
        (u0, v0), (u1, v1) = uv["thumb_tip"], uv["index_tip"]
        ax.plot([u0, u1], [v0, v1], "-", color="lime" if r["plausible"] else "magenta", lw=2)
    ax.set_title(
        f"{Path(path).stem}: thumb red, index cyan, hand yellow; green = plausible", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return Path(path)
