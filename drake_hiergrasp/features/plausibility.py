"""Geometric checks of grasp points against what the camera sees.

Two levels. ``sanity_check`` is what ``predict`` applies to every grasp before returning
it: a tip below (or inside) the table, or far from every point of the object, is no grasp.
``plausibility`` is the stricter judgement of the real-frame benchmark
(``experiments/real_frames.py``) for a frame with no ground-truth pose: both tips near the
object's observed surface, on opposite faces or sides (the segment from thumb to index
passes through the object, behind its visible surface and above the table), and the hand
frame outside the object and above the table.

Everything is in the camera frame C (m); the table is the plane of a ``Segmentation``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from drake_hiergrasp.geometry import mask_bounds

TIPS = ("thumb_tip", "index_tip")


@dataclass
class SanityConfig:
    """Limits of ``sanity_check`` (m)."""

    below_table: float = 0.005
    """A point more than this below the table plane is under (or inside) the table."""
    max_object_distance: float = 0.05
    """A tip farther than this from every object point is not on the object."""


def object_points(depth: np.ndarray, K: np.ndarray, mask: np.ndarray, limit: int = 20000):
    """(N, 3) camera-frame points of the valid depth pixels in ``mask`` (subsampled to at
    most ``limit``, evenly)."""
    r0, r1, c0, c1 = mask_bounds(mask)
    d = depth[r0:r1, c0:c1]
    rows, cols = np.nonzero(mask[r0:r1, c0:c1] & np.isfinite(d) & (d > 0))
    rows, cols = rows + r0, cols + c0  # in the image's row-major order, as over all of it
    if len(rows) > limit:
        keep = np.linspace(0, len(rows) - 1, limit).astype(int)
        rows, cols = rows[keep], cols[keep]
    z = depth[rows, cols].astype(np.float64)
    return np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z], 1)


def height_above(plane_C: np.ndarray, p_C: np.ndarray) -> np.ndarray:
    """Signed height (m) of points above the plane (normal toward the camera)."""
    return np.asarray(p_C) @ plane_C[:3] + plane_C[3]


def nearest_distance(points: np.ndarray, p: np.ndarray) -> float:
    """Distance (m) from ``p`` to the nearest of ``points`` (inf when there are none)."""
    if len(points) == 0:
        return float("inf")
    return float(np.sqrt(((points - p) ** 2).sum(1).min()))


def sanity_check(
    points_C: dict[str, np.ndarray],
    plane_C: np.ndarray,
    obj_points: np.ndarray,
    config: SanityConfig | None = None,
    view: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> str | None:
    """Why these grasp points are no grasp, or None when they pass. ``view`` (depth, K,
    object mask), when given, lets a tip on the object's unseen far side pass (see
    ``plausibility``)."""
    config = config or SanityConfig()
    for name, p in points_C.items():
        if not np.all(np.isfinite(p)):
            return f"the {name.replace('_', ' ')} is not a finite point"
        h = float(height_above(plane_C, p))
        if h < -config.below_table:
            return f"the {name.replace('_', ' ')} is {100 * -h:.1f} cm below the table plane"
    for name in TIPS:
        if name not in points_C:
            continue
        d = nearest_distance(obj_points, points_C[name])
        hidden = view is not None and _on_hidden_side(
            points_C[name], obj_points, *view, config.max_object_distance
        )
        if d > config.max_object_distance and not hidden:
            return (
                f"the {name.replace('_', ' ')} is {100 * d:.1f} cm from the nearest object point "
                f"(more than {100 * config.max_object_distance:.0f} cm)"
            )
    return None


@dataclass
class PlausibilityConfig:
    """Limits of the benchmark's ``plausibility`` judgement (m)."""

    surface_distance: float = 0.02
    """Both tips within this of the object's observed surface (or, for a tip behind the
    object, of its silhouette, no deeper than the object's size: its unseen far side)."""
    behind: float = 0.005
    """A point of the thumb-index segment counts as inside the object when it projects
    onto the object's mask and lies at least this far behind the observed surface."""
    above_table: float = 0.0
    """... and at least this high above the table."""
    samples: int = 41
    """Points sampled along the thumb-index segment."""


@dataclass
class Plausibility:
    """The benchmark's verdict on one grasp (see the module docstring)."""

    plausible: bool
    reasons: list[str] = field(default_factory=list)
    """Why not (empty when plausible)."""
    tip_surface_cm: dict[str, float] = field(default_factory=dict)
    """Distance of each tip to the nearest observed object point (cm)."""
    tip_hidden: dict[str, bool] = field(default_factory=dict)
    """Whether each tip can lie on the object's unseen far side (``_on_hidden_side``)."""
    through_object: bool = False
    hand_outside: bool = False


def _project(K: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.stack(
        [K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2], K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]], 1
    )


def behind_surface(p: np.ndarray, depth: np.ndarray, K: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """For points p (N, 3): how far each lies behind the surface seen at its pixel (m;
    negative in front of it), NaN where the pixel is off the frame, off ``mask`` or
    without depth."""
    h, w = depth.shape
    out = np.full(len(p), np.nan)
    ok = p[:, 2] > 1e-3
    uv = np.full((len(p), 2), -1.0)
    uv[ok] = _project(K, p[ok])
    u, v = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    ok &= (u >= 0) & (u < w) & (v >= 0) & (v < h)
    idx = np.nonzero(ok)[0]
    d = depth[v[idx], u[idx]].astype(np.float64)
    seen = mask[v[idx], u[idx]] & np.isfinite(d) & (d > 0)
    out[idx[seen]] = p[idx[seen], 2] - d[seen]
    return out


def _behind_surface(p: np.ndarray, depth, K, mask, margin: float) -> np.ndarray:
    """For points p (N, 3): projects onto ``mask`` and lies ``margin`` behind the depth
    seen there (the object's inside, or its far side)."""
    g = behind_surface(p, depth, K, mask)
    return np.isfinite(g) & (np.nan_to_num(g, nan=0.0) > margin)


def _on_hidden_side(p, pts, depth, K, mask, tolerance: float) -> bool:
    """Whether ``p`` can lie on the object's unseen far side: it projects onto the object's
    mask (grown by ``tolerance`` at p's depth), behind the surface seen there, and no
    farther behind it than the object's own size (the spread of its observed points)."""
    if len(pts) == 0 or p[2] <= 1e-3:
        return False
    h, w = depth.shape
    u, v = K[0, 0] * p[0] / p[2] + K[0, 2], K[1, 1] * p[1] / p[2] + K[1, 2]
    r = max(1, int(np.ceil(tolerance * K[0, 0] / p[2])))
    u0, u1 = int(np.floor(u)) - r, int(np.ceil(u)) + r + 1
    v0, v1 = int(np.floor(v)) - r, int(np.ceil(v)) + r + 1
    if u1 <= 0 or v1 <= 0 or u0 >= w or v0 >= h:
        return False
    win = mask[max(v0, 0) : min(v1, h), max(u0, 0) : min(u1, w)]
    d = depth[max(v0, 0) : min(v1, h), max(u0, 0) : min(u1, w)]
    seen = win & np.isfinite(d) & (d > 0)
    if not seen.any():
        return False
    size = float(np.linalg.norm(np.percentile(pts, 98, 0) - np.percentile(pts, 2, 0)))
    front = float(d[seen].min())
    return front - tolerance <= p[2] <= float(d[seen].max()) + size + tolerance


def plausibility(
    points_C: dict[str, np.ndarray],
    depth: np.ndarray,
    K: np.ndarray,
    object_mask: np.ndarray,
    plane_C: np.ndarray,
    config: PlausibilityConfig | None = None,
) -> Plausibility:
    """Judges grasp points against the observed object (``object_mask``: the target's
    pixels in the frame) and the table plane."""
    config = config or PlausibilityConfig()
    pts = object_points(depth, K, object_mask)
    reasons = []
    dist = {t: nearest_distance(pts, points_C[t]) for t in TIPS}
    hidden = {
        t: _on_hidden_side(points_C[t], pts, depth, K, object_mask, config.surface_distance)
        for t in TIPS
    }
    for t, d in dist.items():
        if d > config.surface_distance and not hidden[t]:
            reasons.append(f"{t.replace('_', ' ')} {100 * d:.1f} cm from the object's surface")
    p_T, p_I = points_C["thumb_tip"], points_C["index_tip"]
    s = np.linspace(0, 1, config.samples)[:, None]
    seg = p_T[None] + s * (p_I - p_T)[None]
    inside = _behind_surface(seg, depth, K, object_mask, config.behind)
    inside &= height_above(plane_C, seg) > config.above_table
    through = bool(inside.any())
    if not through:
        reasons.append(
            "the thumb-index segment does not pass through the object (tips on one side)"
        )
    H = points_C["hand_frame"]
    hand_in_object = bool(_behind_surface(H[None], depth, K, object_mask, config.behind)[0])
    hand_above = float(height_above(plane_C, H)) > 0
    if hand_in_object:
        reasons.append("the hand frame is inside the object")
    if not hand_above:
        reasons.append("the hand frame is below the table")
    for t in TIPS:
        if float(height_above(plane_C, points_C[t])) < 0:
            reasons.append(f"the {t.replace('_', ' ')} is below the table")
    return Plausibility(
        plausible=not reasons,
        reasons=reasons,
        tip_surface_cm={t: 100 * d for t, d in dist.items()},
        tip_hidden=hidden,
        through_object=through,
        hand_outside=not hand_in_object and hand_above,
    )
