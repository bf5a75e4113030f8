"""Grasp points anchored to the object's observed extent (a refinement after the vote).

The features say where to grasp: which side of the object the hand comes from, along which
line the thumb and index close, at what height. How far each point lies from the object's
edges they place less well: a feature sits where its pattern is (often mid-face), and its
learned offset to the end effector is an average over the training objects, so on a wider
or narrower box the tips land centimetres from where the grasp rule puts them.

The observed points of the object fix those distances. For each end effector and each of
three axes of the voted grasp (``grasp``: horizontal, thumb → index; ``side``: horizontal,
toward the hand; ``up``: the table's normal) learning (``learn_anchors``) measures the
demonstrated point's offset from a few anchors of the object's extent along that axis (its
near end, centre and far end; for ``up``: the table, the object's top, or a fraction of the
top's height) and keeps, per end effector and axis, the anchor whose offset varied least
over the demonstrations, with the median offset. At test time (``anchor_grasp``) each voted
point is moved along each axis to that anchor plus that offset: all the way where the
object is known to be the frame's only one (or a mask target's), else by at most
``AnchorConfig.max_shift`` in full; where the frame holds other objects, an anchor farther
away is likely another object's, and the move fades to none at twice that. Where turning the
demonstrations' grasp lines onto the nearest side of the object's footprint made their
offsets more consistent (boxes), the voted line is first turned onto the nearest side too.
Where it did not (cylinders, whose footprint has no sides) but the demonstrations' grasp
lines all lay along one direction of a level frame of the view (``LINE_FRAMES``: the
cylinders' rule closes the fingers square to the image's right, laid on the table), the
voted line is turned onto that direction (``Anchors.line``).

Everything is in the camera frame C (m).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import cached_property

import cv2
import numpy as np

from drake_hiergrasp.features.plausibility import height_above, object_points
from drake_hiergrasp.perception.masked_cnn import Perception

AXES = ("grasp", "side", "up")
HORIZONTAL_ANCHORS = ("near", "centre", "far", "tips")
UP_ANCHORS = ("table", "top", "fraction", "tips")
"""Anchors along each axis; 'tips' (the hand frame's only) is the anchored tips' midpoint."""
HAND_ANCHORS = ("prefer-tips", "tips", "any")
"""What ``learn_anchors`` anchors the hand frame to along each axis
(``FeatureConfig.hand_anchor``): the tips' midpoint unless another anchor fits the
demonstrations clearly better (``HAND_TIPS_TOLERANCE``), the tips' midpoint always, or
whichever anchor fits best."""
HAND_TIPS_TOLERANCE = 0.75
"""With 'prefer-tips', the hand frame follows the tips along an axis unless another
anchor's residual on the demonstrations is below this times the tips' (the fingers hold
the hand; an anchor on the object's extent that fits the training boxes a little better
does not carry over to a box of another height). Measured on the development renders'
folds: boxes 0.85-1.0 on every axis (the table under the hand fitted 0.85 of the tips
with the flat bandage box left out, and then missed it by 3.5 cm), cylinders 0.4-0.55
along the grasp and side axes (the hand wraps the cylinder: its far side places it)."""
LINE_FRAMES = ("camera", "view")
"""The level frames (x, y horizontal, y = up × x) a grasp line may be learned in
(``Anchors.line``): 'camera', x the camera's x axis (the image's right) laid on the table;
'view', x from the camera toward the object along the table (``view_frame``)."""
LINE_SPREAD_DEG = 5.0
"""``Anchors.line`` is learned where the demonstrations' grasp lines lie within this of
their mean direction (rms, degrees) in one of ``LINE_FRAMES``. Set from the demonstrations'
own spread before any grasp was measured with it: the development renders' cylinders lie
1.8 deg (paper-like) and 2.0 deg (realistic) about the camera frame's mean (the tips the IK
reached; the rule's own line is the frame's y axis), 12 and 5 deg about the view frame's;
their boxes 23-24 deg in both."""
PRIOR_AGREEMENT = 0.9
"""``Anchors.direction`` is kept when it picks this share of the demonstrations' own
footprint sides."""
TIPS = "tips"
"""The tips' midpoint (the hand frame's 'tips' anchor), a pseudo-point in learning."""
SNAP_TOLERANCE = 1.05
"""Learning snaps to the footprint when the demonstrations' residual snapped is at most this
times their residual as demonstrated (``learn_anchors``). Measured: boxes 0.87-0.92 on the
paper-like renders and 0.999 on the realistic ones (a near tie, which the quantile footprint
of commit 6bc2324 turned to 1.004, and so off), cylinders 2.0-3.5."""


@dataclass(frozen=True)
class AnchorConfig:
    """How the object's extent is measured and how far a point may be moved."""

    quantile: float = 0.02
    """An extent's ends are these quantiles of the object's points along the axis (and
    1 minus it): robust to a few stray depth pixels."""
    min_height: float = 0.01
    """Object points lower than this above the table are not used (m)."""
    min_points: int = 50
    """Fewer object points than this: the grasp is left as voted."""
    max_shift: float = 0.04
    """Where the perception saw more than one object (clutter: the extent measured is less
    likely the grasped object's), a tip is moved all the way to its anchor along an axis
    when that is at most this far (m), and farther by less, to none at twice this distance.
    Where it saw one (a scene of one, or a mask target's) the tip goes all the way."""
    hand_max_shift: float = 0.10
    """The same for the hand frame (m), except along an axis where it follows the tips:
    they are the grasp's own, already anchored, so the hand goes all the way there."""


@dataclass
class Anchors:
    """What ``learn_anchors`` learned: per end effector and axis, (anchor, offset)."""

    rules: dict[str, dict[str, tuple[str, float]]]
    snap: bool
    config: AnchorConfig = field(default_factory=AnchorConfig)
    spread: dict[str, dict[str, float]] = field(default_factory=dict)
    """Per end effector and axis: the kept anchor's residual on the demonstrations (m, rms)."""
    direction: tuple[float, float, float, float] | None = None
    """With ``snap``: the demonstrations' mean grasp and side directions in the object's
    view frame (``view_frame``: x from the camera toward the object along the table, y to
    its left; grasp x, y, side x, y), where those picked the footprint side of every demonstration's grasp line; the
    footprint side a prediction snaps to is then the one nearest them, not the voted line's.
    None: the voted line picks."""
    max_size: float | None = None
    """The longest footprint side among the demonstrated objects (m, ``footprint_size``):
    where the frame may hold several objects, a region more than ``SPLIT_SIZE_RATIO`` times
    this is split at its depth edges (``depth_parts``). None (older models): never split."""
    line: tuple[float, float, float, float] | None = None
    """Without ``snap``: the demonstrations' grasp and side directions in the level frame
    ``line_frame`` (grasp x, y, side x, y), where their grasp lines all lay within
    ``LINE_SPREAD_DEG`` of it; a prediction's grasp line is turned onto it. None: the voted
    line stays."""
    line_frame: str = LINE_FRAMES[0]
    """The frame of ``line`` (``LINE_FRAMES``)."""

    def to_json(self) -> dict:
        return {
            "rules": {
                e: {a: [n, float(o)] for a, (n, o) in r.items()} for e, r in self.rules.items()
            },
            "snap": bool(self.snap),
            "direction": None if self.direction is None else [float(x) for x in self.direction],
            "config": asdict(self.config),
            "spread": self.spread,
            "max_size": None if self.max_size is None else float(self.max_size),
            "line": None if self.line is None else [float(x) for x in self.line],
            "line_frame": self.line_frame,
        }


@dataclass(frozen=True)
class Anchored:
    """What ``anchor_grasp`` did."""

    points_C: dict[str, np.ndarray]
    shift_C: dict[str, np.ndarray]
    """Per end effector, how far it moved (m, camera frame); zero when left as voted."""
    moved: bool
    reason: str = ""
    """Why the grasp was left as voted (empty when it was anchored)."""


@dataclass(frozen=True)
class _Extent:
    """An object's points above the table, its footprint's sides and its top."""

    points: np.ndarray
    heights: np.ndarray
    up: np.ndarray
    plane: np.ndarray

    @cached_property
    def sides(self) -> tuple[np.ndarray, np.ndarray]:
        """``footprint_sides`` (computed once: learning snaps each demonstration often)."""
        return footprint_sides(self)

    @cached_property
    def view(self) -> tuple[np.ndarray, np.ndarray]:
        """``view_frame`` (computed once)."""
        return view_frame(self)


def object_extent(
    depth: np.ndarray,
    K: np.ndarray,
    regions: list[np.ndarray],
    plane_C: np.ndarray,
    near_C: np.ndarray,
    config: AnchorConfig,
) -> _Extent | None:
    """The object region nearest ``near_C`` (its points above the table), or None when it
    has fewer than ``config.min_points`` points. ``near_C``: a point (3,), or several (k, 3),
    whose distances to a region's nearest point are summed."""
    best, best_d = None, np.inf
    for mask in regions:
        P = object_points(depth, K, mask, limit=8000)
        if len(P) == 0:
            continue
        h = height_above(plane_C, P)
        keep = h > config.min_height
        if keep.sum() < config.min_points:
            continue
        d = sum(
            float(np.sqrt(((P[keep] - q) ** 2).sum(1).min())) for q in np.reshape(near_C, (-1, 3))
        )
        if d < best_d:
            best, best_d = (P[keep], h[keep]), d
    if best is None:
        return None
    n = np.asarray(plane_C[:3], float)
    up = n / np.linalg.norm(n)
    return _Extent(best[0], best[1], up, np.asarray(plane_C, float))


def perceived_extent(
    perception: Perception,
    near_C: np.ndarray,
    config: AnchorConfig | None = None,
    max_size: float | None = None,
    tips_C: np.ndarray | None = None,
) -> _Extent | None:
    """``object_extent`` of a perceived frame's object regions (its segmentation's).

    Where the frame may hold several objects (``Segmentation.one_object`` False) and the
    region nearest ``near_C`` has a footprint over ``SPLIT_SIZE_RATIO`` times ``max_size``
    (the demonstrated objects' largest), it is taken to hold touching objects: it is split
    at its depth edges (``depth_parts``) and the part nearest the voted tips ``tips_C``
    (2, 3) is the extent (the tips' midpoint lies inside the object, as far from it as
    from a neighbour that touches it; the tips lie on it)."""
    seg, f = perception.segmentation, perception.frame
    config = config or AnchorConfig()
    regions = seg.objects or [seg.raw_mask]
    ext = object_extent(f.depth, f.K, regions, seg.plane_C, near_C, config)
    if ext is None or seg.one_object or max_size is None:
        return ext
    if footprint_size(ext) <= SPLIT_SIZE_RATIO * max_size:
        return ext
    parts = [p for m in regions for p in depth_parts(f.depth, m)]
    near = near_C if tips_C is None else tips_C
    return object_extent(f.depth, f.K, parts, seg.plane_C, near, config) or ext


SPLIT_SIZE_RATIO = 1.25
SPLIT_DEPTH_JUMP = 0.01
"""``perceived_extent`` splits a region whose footprint is over ``SPLIT_SIZE_RATIO`` times
the demonstrated objects' largest, at neighbouring pixels whose depths differ by more than
``SPLIT_DEPTH_JUMP`` (m). In the clutter scenes a distractor may touch the target, and the
two are then one region: its far end, its centre and its footprint's sides were partly the
distractor's, and the anchoring moved the tips there (the right object chosen, the
grasp 5-17 cm off). Where no distractor touches, the region is the object's size and is
used whole, so a single object's noisy depth (the realistic renders) is never split.
Chosen on the paper-like development renders' clutter scenes (seeds 31-33, 72 scenes):
failed cases with the object chosen first 3 -> 1 (of the targets' regions, 24 were over
1.1 times the largest demonstrated footprint, the merged ones 1.15-2.1 times; 1.1 and
1.25 gave the same), with the whole scene in one mask 9 -> 8; realistic development
renders' Table I unchanged. The split part nearest the voted tips is taken, not the one
nearest their midpoint, which lies inside the object, as near a touching neighbour as
its own surface (a can's grasp moved onto the ball touching it)."""


def depth_parts(depth: np.ndarray, mask: np.ndarray, min_pixels: int = 100) -> list[np.ndarray]:
    """``mask`` split into the parts its depth edges (a jump over ``SPLIT_DEPTH_JUMP``
    between neighbouring pixels) and a pixel's erosion separate: touching objects meet at
    an edge of the view where one stands in front of the other. Parts under
    ``min_pixels`` are dropped; none left: ``[mask]``."""
    d = np.where(np.isfinite(depth) & mask, depth, np.nan).astype(np.float32)
    edge = ~np.isfinite(d)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = d[max(dy, 0) :, max(dx, 0) : d.shape[1] + min(dx, 0)]
        b = d[: d.shape[0] - dy, max(-dx, 0) : d.shape[1] - max(dx, 0)]
        with np.errstate(invalid="ignore"):
            jump = np.abs(a - b) > SPLIT_DEPTH_JUMP
        edge[max(dy, 0) :, max(dx, 0) : d.shape[1] + min(dx, 0)] |= jump
        edge[: d.shape[0] - dy, max(-dx, 0) : d.shape[1] - max(dx, 0)] |= jump
    inside = cv2.erode((mask & ~edge).astype(np.uint8), np.ones((3, 3), np.uint8))
    n, labels = cv2.connectedComponents(inside, connectivity=4)
    parts = [labels == i for i in range(1, n)]
    parts = [p for p in parts if p.sum() >= min_pixels]
    return parts or [mask]


def footprint_size(ext: _Extent, quantile: float = AnchorConfig.quantile) -> float:
    """The longer side (m) of the object's footprint (``footprint_sides``), between its
    points' ``quantile`` and 1 - ``quantile`` along each side."""
    return float(
        max(np.diff(np.quantile(ext.points @ a, [quantile, 1 - quantile]))[0] for a in ext.sides)
    )


def anchor_perceived(
    points: dict[str, np.ndarray], perception: Perception, anchors: Anchors
) -> Anchored:
    """``anchor_grasp`` on the perceived object nearest the voted tips' midpoint, its
    extent measured as ``anchors`` were learned (``Anchors.config``, ``perceived_extent``);
    ``one_object`` as the segmentation says (``Segmentation.one_object``)."""
    mid = (points["thumb_tip"] + points["index_tip"]) / 2
    tips = np.stack([points["thumb_tip"], points["index_tip"]])
    ext = perceived_extent(perception, mid, anchors.config, anchors.max_size, tips)
    return anchor_grasp(points, ext, anchors, perception.segmentation.one_object)


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-6 else None


def grasp_axes(points: dict[str, np.ndarray], up: np.ndarray):
    """(grasp, side) horizontal unit axes of a grasp: thumb → index, and toward the hand
    frame; None when the tips coincide or the hand is on their line."""
    p_T, p_I, p_H = points["thumb_tip"], points["index_tip"], points["hand_frame"]
    t = _unit((p_I - p_T) - ((p_I - p_T) @ up) * up)
    if t is None:
        return None
    e = p_H - (p_T + p_I) / 2
    e = _unit(e - (e @ up) * up - (e @ t) * t)
    if e is None:
        return None
    return t, e


def footprint_sides(ext: _Extent) -> tuple[np.ndarray, np.ndarray]:
    """The two horizontal directions of the sides of the object's footprint: the enclosing
    rectangle on the table of its points of least area (``footprint_angle``), once the
    points that stand apart from their neighbours are dropped (``inlying_points``).

    The rectangle is set by the extreme points, so a few stray depth pixels turn it: on the
    development real frames (m2t2_real) a streak of mixed pixels trailing from a box's edge
    along the view set the rectangle's diagonal, and it turned 30-50 deg between 1280x720
    and 640x360 (the granola bar box of frame 03, the fruit snacks box of 02: grasps 8.4 and
    9.6 cm apart). Without the strays the sides stay within 3 deg at both resolutions and
    lie along the boxes' seen faces. (Tried before and withdrawn: the rectangle between the
    points' 2 % quantiles, commit 6bc2324, and the direction of the densest seen face,
    session 13.)"""
    up = ext.up
    a = _unit(np.cross(up, [1.0, 0.0, 0.0]))
    if a is None:
        a = _unit(np.cross(up, [0.0, 1.0, 0.0]))
    b = np.cross(up, a)
    pts = inlying_points(ext.points)
    xy = np.stack([pts @ a, pts @ b], 1).astype(np.float32)
    angle = footprint_angle(xy)
    u = np.cos(angle) * a + np.sin(angle) * b
    return u, np.cross(up, u)


FOOTPRINT_STEP_DEG = 0.25
FOOTPRINT_SMOOTH_DEG = 10.0
"""``footprint_angle``: the rectangle's area is sampled every ``FOOTPRINT_STEP_DEG`` and
averaged over +-``FOOTPRINT_SMOOTH_DEG`` before its minimum is taken. Chosen on the 11
boxes of the development real sources, the angle's change between 1280x720 and 640x360:
mean 1.33, max 2.65 deg with ``cv2.minAreaRect``;
averaged over +-3 deg 0.77 / 2.0; +-6 0.57 / 2.0; +-10 0.41 / 0.75. For a rectangle the
area is symmetric about its minimum, so the average leaves that where it is."""


def footprint_angle(xy: np.ndarray) -> float:
    """The angle (radians, in [0, pi/2)) of the sides of the rectangle of least area round
    the points ``xy`` (N, 2), the area first averaged over nearby angles.

    The smallest enclosing rectangle (``cv2.minAreaRect``) lies along one edge of the
    points' hull, so where two edges give nearly the same area a point or two decides
    between them: on the development real frames the fruit snacks box of m2t2_real/02
    turned 2.3 deg between 1280x720 and 640x360, its grasp 1.0 cm. Averaged, the area is
    a smooth function of the angle whose minimum moves little with the hull (paper-like
    development renders: Table I unchanged to 0.01 cm)."""
    hull = cv2.convexHull(np.asarray(xy, np.float32)).reshape(-1, 2).astype(float)
    theta = np.radians(np.arange(0.0, 90.0, FOOTPRINT_STEP_DEG))
    c, s = np.cos(theta), np.sin(theta)
    x = hull[:, :1] * c + hull[:, 1:] * s  # (hull, angles): along u
    y = -hull[:, :1] * s + hull[:, 1:] * c  # along up x u
    area = np.ptp(x, axis=0) * np.ptp(y, axis=0)
    k = int(round(FOOTPRINT_SMOOTH_DEG / FOOTPRINT_STEP_DEG))
    padded = np.concatenate([area[-k:], area, area[:k]])  # the area's period is 90 deg
    smooth = np.convolve(padded, np.ones(2 * k + 1) / (2 * k + 1), mode="valid")
    return float(theta[int(np.argmin(smooth))])


OUTLIER_NEIGHBOURS = 20
OUTLIER_STD_RATIO = 2.0
"""``inlying_points``: a point whose mean distance to its ``OUTLIER_NEIGHBOURS`` nearest
neighbours exceeds the mean over all points by this many standard deviations is a stray
(open3d's statistical outlier removal, with its documentation's settings)."""


def inlying_points(points: np.ndarray) -> np.ndarray:
    """``points`` (N, 3) without the strays (open3d's ``remove_statistical_outlier``):
    mixed depth pixels at an object's edges stand apart from the surface points, which
    lie densely on the object's faces. Fewer than ``2 * OUTLIER_NEIGHBOURS`` points come
    back as they are."""
    import open3d as o3d

    if len(points) < 2 * OUTLIER_NEIGHBOURS:
        return points
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    _, keep = cloud.remove_statistical_outlier(OUTLIER_NEIGHBOURS, OUTLIER_STD_RATIO)
    return points[np.asarray(keep, dtype=np.int64)]


def view_frame(ext: _Extent) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal axes (x, y) of the object's view: x from the camera toward the object
    along the table, y = up × x."""
    c = ext.points.mean(axis=0)  # the camera is at the origin of C
    x = _unit(c - (c @ ext.up) * ext.up)
    if x is None:  # seen from straight above: the image's up direction
        x = _unit(np.array([0.0, -1.0, 0.0]) + ext.up[1] * ext.up)
    return x, np.cross(ext.up, x)


def _in_view(d: np.ndarray, ext: _Extent) -> np.ndarray:
    x, y = ext.view
    return np.array([d @ x, d @ y])


def _from_view(d2: np.ndarray, ext: _Extent) -> np.ndarray:
    x, y = ext.view
    return d2[0] * x + d2[1] * y


def _snapped(t: np.ndarray, e: np.ndarray, ext: _Extent) -> tuple[np.ndarray, np.ndarray]:
    u, v = ext.sides
    t2 = max((u, -u, v, -v), key=lambda x: float(x @ t))
    e2 = np.cross(ext.up, t2)
    return t2, e2 * np.sign(e2 @ e)


def _anchor_values(ext: _Extent, axes: dict[str, np.ndarray], q: float) -> dict[str, np.ndarray]:
    """Per axis, the anchors' positions (m along the axis; for 'up', heights)."""
    out = {}
    for name in ("grasp", "side"):
        s = ext.points @ axes[name]
        lo, hi = np.quantile(s, q), np.quantile(s, 1 - q)
        out[name] = np.array([lo, (lo + hi) / 2, hi])
    out["up"] = np.array([0.0, float(np.quantile(ext.heights, 1 - q))])
    return out


def _coordinate(p: np.ndarray, name: str, axes: dict[str, np.ndarray], ext: _Extent) -> float:
    if name == "up":
        return float(height_above(ext.plane, p))
    return float(p @ axes[name])


def _target(
    rule: tuple[str, float], name: str, values: dict[str, np.ndarray], tips: float
) -> float:
    anchor, offset = rule
    if anchor == "tips":
        return tips + offset
    v = values[name]
    if name == "up":
        return offset * v[1] if anchor == "fraction" else v[UP_ANCHORS.index(anchor)] + offset
    return v[HORIZONTAL_ANCHORS.index(anchor)] + offset


def learn_anchors(
    demos: list[tuple[dict[str, np.ndarray], _Extent | None]],
    config: AnchorConfig | None = None,
    hand_anchor: str = "prefer-tips",
) -> Anchors | None:
    """The anchors of ``demos`` (per demonstration: its end effectors' points and the
    demonstrated object's extent, ``object_extent``); None when fewer than 2 have both.
    ``hand_anchor`` (``HAND_ANCHORS``): where the hand frame is anchored."""
    if hand_anchor not in HAND_ANCHORS:
        raise ValueError(f"hand_anchor must be one of {HAND_ANCHORS}, got {hand_anchor!r}")
    config = config or AnchorConfig()
    usable = [
        (p | {TIPS: (p["thumb_tip"] + p["index_tip"]) / 2}, x)
        for p, x in demos
        if x is not None and grasp_axes(p, x.up) is not None
    ]
    if len(usable) < 2:
        return None
    # Snap the grasp line onto the footprint's sides only where that does not make the
    # demonstrations less consistent (boxes; not cylinders, whose footprint has no sides).
    # A near tie snaps (``SNAP_TOLERANCE``): the demonstrations' own lines are the rule's,
    # a prediction's line is voted, and the footprint's side corrects its turn.
    # The tips' midpoint counts in the choice (it weighs the grasp line's placement as a
    # whole, beside each tip's): chosen on the development real sources, where leaving it
    # out lost 2 of 11 plausible cuboid grasps.
    # (The choice to snap weighs every anchor, whatever ``hand_anchor`` keeps after.)
    fits = {snap: fit_rules(usable, snap, config) for snap in (False, True)}
    total = {s: sum(v for r in fits[s][1].values() for v in r.values()) for s in fits}
    snap = total[True] <= SNAP_TOLERANCE * total[False]
    # Unsnapped, the demonstrations' lines may still share one direction of a level frame
    # (cylinders: the camera's); the rules are then fitted along it, as predictions use it.
    line, line_frame = (None, LINE_FRAMES[0]) if snap else _line(usable)
    if hand_anchor != "any" or line is not None:
        fits[snap] = fit_rules(usable, snap, config, hand_anchor, (line, line_frame))
    rules, spread = ({k: v for k, v in d.items() if k != TIPS} for d in fits[snap])
    direction = _direction(usable) if snap else None
    max_size = max(footprint_size(x) for _, x in usable)
    return Anchors(rules, snap, config, spread, direction, max_size, line, line_frame)


def level_frame(ext: _Extent, frame: str) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal axes (x, y = up × x) of the level frame ``frame`` (``LINE_FRAMES``) for
    the object ``ext``; 'camera' falls back on 'view' where the camera's x axis is
    vertical."""
    if frame == "camera":
        x = _unit(np.array([1.0, 0.0, 0.0]) - ext.up[0] * ext.up)
        if x is not None:
            return x, np.cross(ext.up, x)
    return ext.view


def _line(usable: list) -> tuple[tuple[float, float, float, float] | None, str]:
    """The demonstrations' grasp and side directions in the level frame where their grasp
    lines spread least, and that frame (``Anchors.line``, ``Anchors.line_frame``); None
    where even there they spread more than ``LINE_SPREAD_DEG``."""
    best = None
    for frame in LINE_FRAMES:
        g, e = [], []
        for p, x in usable:
            t, s = grasp_axes(p, x.up)
            fx, fy = level_frame(x, frame)
            g.append([t @ fx, t @ fy])
            e.append([s @ fx, s @ fy])
        mean = _unit(np.mean(g, axis=0))
        if mean is None:
            continue
        cos = np.clip(np.asarray(g) @ mean / np.linalg.norm(g, axis=1), -1.0, 1.0)
        spread = float(np.degrees(np.sqrt(np.mean(np.arccos(cos) ** 2))))
        if best is None or spread < best[0]:
            best = (spread, frame, mean, np.mean(e, axis=0))
    if best is None or best[0] > LINE_SPREAD_DEG:
        return None, LINE_FRAMES[0]
    _, frame, g, e = best
    side = np.array([-g[1], g[0]])  # up × grasp, to the side the hands were on
    side = side * (1.0 if side @ e >= 0 else -1.0)
    return (float(g[0]), float(g[1]), float(side[0]), float(side[1])), frame


def _line_axes(line, frame: str, ext: _Extent) -> tuple[np.ndarray, np.ndarray]:
    """(grasp, side) axes of the learned line ``line`` in ``frame`` for the object ``ext``."""
    fx, fy = level_frame(ext, frame)
    return line[0] * fx + line[1] * fy, line[2] * fx + line[3] * fy


def _direction(usable: list) -> tuple[float, float, float, float] | None:
    """The grasp and side directions, in each object's view frame, that pick the most
    demonstrations' own footprint sides (``Anchors.direction``); None when even the best
    picks fewer than ``PRIOR_AGREEMENT`` of them."""
    axes = [(grasp_axes(p, x.up), x) for p, x in usable]
    side = _unit(np.mean([_in_view(e, x) for (_, e), x in axes], axis=0))
    mean = _unit(np.mean([_in_view(t, x) for (t, _), x in axes], axis=0))
    if side is None or mean is None:
        return None
    own = [_snapped(t, e, x) for (t, e), x in axes]
    best = (-1, 0.0, None)
    for a in np.radians(np.arange(-90.0, 90.1, 5.0)):
        g = np.array([np.cos(a), np.sin(a)])
        agree = sum(
            bool(o[0] @ p[0] > 0.99 and o[1] @ p[1] > 0.99)
            for o, p in zip(
                own, (_snapped(_from_view(g, x), _from_view(side, x), x) for _, x in axes)
            )
        )
        closeness = float(g @ mean)  # ties: the direction nearest the mean
        if (agree, closeness) > best[:2]:
            best = (agree, closeness, g)
    agree, _, g = best
    if agree < PRIOR_AGREEMENT * len(axes):
        return None
    return (float(g[0]), float(g[1]), float(side[0]), float(side[1]))


def fit_rules(
    usable: list, snap: bool, config: AnchorConfig, hand_anchor: str = "any", line=(None, None)
):
    """Per end effector and axis, the anchor with the smallest residual over the
    demonstrations ``usable`` ((points, extent) pairs as ``learn_anchors`` keeps them: the
    points with the tips' midpoint under ``TIPS``), grasp lines snapped onto the footprint,
    or along a learned ``line`` ((``Anchors.line``, its frame); None: each their own): (rules,
    residuals (m, rms)). The hand frame's anchor is among the tips
    alone where ``hand_anchor`` is 'tips', among the tips and the anchors that fit clearly
    better (``HAND_TIPS_TOLERANCE``) where it is 'prefer-tips'."""
    rows = []
    for pts, ext in usable:
        t, e = grasp_axes(pts, ext.up)
        if snap:
            t, e = _snapped(t, e, ext)
        elif line[0] is not None:
            t, e = _line_axes(line[0], line[1], ext)
        axes = {"grasp": t, "side": e, "up": ext.up}
        values = _anchor_values(ext, axes, config.quantile)
        rows.append(
            {
                (k, n): (_coordinate(p, n, axes, ext), values[n])
                for k, p in pts.items()
                for n in AXES
            }
        )
    rules, spread = {}, {}
    for k in usable[0][0]:
        rules[k], spread[k] = {}, {}
        for n in AXES:
            x = np.array([r[(k, n)][0] for r in rows])
            v = np.array([r[(k, n)][1] for r in rows])
            candidates = []
            for j, anchor in enumerate(UP_ANCHORS if n == "up" else HORIZONTAL_ANCHORS):
                if k == "hand_frame" and hand_anchor == "tips" and anchor != "tips":
                    continue
                if anchor == "tips":
                    if k != "hand_frame":
                        continue
                    mid = np.array([r[(TIPS, n)][0] for r in rows])
                    off = float(np.median(x - mid))
                    res = x - mid - off
                elif anchor == "fraction":
                    top = v[:, 1]
                    off = float(np.median(x / np.maximum(top, 1e-3)))
                    res = x - off * top
                else:
                    off = float(np.median(x - v[:, j]))
                    res = x - v[:, j] - off
                candidates.append((float(np.sqrt(np.mean(res**2))), anchor, off))
            if k == "hand_frame" and hand_anchor == "prefer-tips":
                tips = next(c for c in candidates if c[1] == TIPS)
                candidates = [c for c in candidates if c[0] < HAND_TIPS_TOLERANCE * tips[0]]
                candidates = candidates or [tips]
            rms, anchor, off = min(candidates)
            rules[k][n] = (anchor, off)
            spread[k][n] = rms
    return rules, spread


def anchor_grasp(
    points: dict[str, np.ndarray], ext: _Extent | None, anchors: Anchors, one_object: bool = False
) -> Anchored:
    """Moves the voted ``points`` onto the object's extent ``ext`` as ``anchors`` say
    (see the module docstring); leaves them as voted, with the reason, when the object
    has too few points or the grasp has no axes. ``one_object``: ``ext`` is known to be
    the grasped object's (the frame's only object region, or a mask target's), so every
    point goes all the way to its anchor; otherwise an anchor farther than the limit moves
    it less, to nothing at twice the limit (clutter).

    (The fade made the grasp jump with the extent: at 1.5 times the limit, a centimetre
    more to the anchor moved a tip 1.5 cm less; on the m2t2_real targets, half-resolution
    shifts of 2.5-3.3 cm on cylinders whose voted tips sat mid-object. A move clipped at the
    limit passed the vote's own jitter through instead: m2t2_real/01's Cheez-It box, 15.6 cm
    across its grasp line, had its thumb voted about 7 cm from the near face, and the 1.1 cm
    its vote moved between 1280x720 and 640x360 moved the grasp. All the way, the tips sit
    where the extent says at both resolutions; development real sources (the contact step
    off): half-resolution shift median 0.17 -> 0.16 cm, max 1.17 -> 0.77 cm, one of 11 boxes
    less plausible (m2t2_real/02's fruit snacks box, 3 cm thin, its thumb now at the corner); realistic development renders, Table
    I cuboids 0.72 / 0.83 / 1.58 -> 0.54 / 0.68 / 1.51 cm; paper-like renders unchanged.)"""
    zero = {k: np.zeros(3) for k in points}
    if ext is None:
        return Anchored(dict(points), zero, False, "too few object points above the table")
    axes0 = grasp_axes(points, ext.up)
    if axes0 is None:
        return Anchored(dict(points), zero, False, "the grasp has no thumb-index line")
    cfg = anchors.config
    t, e = axes0
    new = {k: np.asarray(p, float).copy() for k, p in points.items()}
    if anchors.snap or anchors.line is not None:
        if not anchors.snap:
            t, e = _line_axes(anchors.line, anchors.line_frame, ext)
        elif anchors.direction is not None:
            d = np.asarray(anchors.direction)
            t, e = _snapped(_from_view(d[:2], ext), _from_view(d[2:], ext), ext)
        else:
            t, e = _snapped(t, e, ext)
        # Turn the tips about their midpoint onto the line (width and slope kept).
        mid = (new["thumb_tip"] + new["index_tip"]) / 2
        w = new["index_tip"] - new["thumb_tip"]
        rise = float(w @ ext.up)
        run = float(np.linalg.norm(w - rise * ext.up))
        half = 0.5 * (run * t + rise * ext.up)
        new["thumb_tip"], new["index_tip"] = mid - half, mid + half
    axes = {"grasp": t, "side": e, "up": ext.up}
    values = _anchor_values(ext, axes, cfg.quantile)

    def move(p: np.ndarray, rules: dict, n: str, limit: float) -> np.ndarray:
        tips = _coordinate((new["thumb_tip"] + new["index_tip"]) / 2, n, axes, ext)
        d = _target(rules[n], n, values, tips) - _coordinate(p, n, axes, ext)
        if rules[n][0] == TIPS:  # the grasp's own (anchored) tips: always this object's
            return d * axes[n]
        if one_object:  # the extent is this object's: all the way
            return d * axes[n]
        # An anchor farther than the limit is less and less likely this object's
        # (clutter): the move fades to nothing at twice the limit.
        return float(np.clip(2 - abs(d) / limit, 0, 1)) * d * axes[n]

    for k in sorted(new, key=lambda k: k == "hand_frame"):  # the hand after the tips
        p, rules = new[k], anchors.rules.get(k)
        if rules is None:
            continue
        limit = cfg.hand_max_shift if k == "hand_frame" else cfg.max_shift
        new[k] = p + sum(move(p, rules, n, limit) for n in AXES)
    shift = {k: new[k] - np.asarray(points[k], float) for k in points}
    return Anchored(new, shift, True)
