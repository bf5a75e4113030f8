"""What a trained grasp model is: its types, and the frames its offsets live in.

Paper Section IV: a model holds, per end effector (hand frame ← conv-4 features; thumb and
index tips ← conv-3 features), the kept features and their grasp offsets — the offset from
the feature's 3D position to the demonstrated end effector in each demonstration. Learning
(``features.learning``) makes a ``GraspModel``; prediction (``features.prediction``) traces
its features on a new frame and turns their votes into a ``GraspPrediction``.

Offsets are expressed in the table frame T of each frame (z up the table's normal, x the
camera's viewing direction along the table, ``table_rotation``), so a model carries over to
other camera poses. The demonstrated hand is summarised in the grasp frame G of the thumb
and index tips (``grasp_frame``), so the robot's hand can be placed from predicted tips.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from drake_hiergrasp.errors import LearningError
from drake_hiergrasp.features.anchoring import Anchors
from drake_hiergrasp.features.tracing import LocateRule
from drake_hiergrasp.perception.backbones import Backbone
from drake_hiergrasp.perception.masked_cnn import Perception, PerceptionConfig
from drake_hiergrasp.robot.joints import HAND_FRAME, HAND_JOINTS

EFFECTORS = ("hand_frame", "thumb_tip", "index_tip")
# Which layer's features each end effector is associated with (paper Section IV-B).
EFFECTOR_LEVEL = {"hand_frame": 4, "thumb_tip": 3, "index_tip": 3}
VOTING = ("mean", "strongest")
"""How a model's fired features make a grasp point (``GraspModel.voting``)."""


@dataclass
class FeatureConfig:
    """Parameters of feature learning (paper defaults)."""

    n5: int = 5
    n4: int = 5
    n3: int = 5
    n: int = 15
    """Features kept per end effector."""
    eps: float = 1e-3
    """Added inside the logs that rank filters (``features.learning``): many in-mask units
    are exactly zero, and the ranking should not be decided by them."""
    min_located_fraction: float = 0.5
    """A feature must be located in this fraction of the demonstrations to be kept."""
    min_votes: int = 2
    """Fewer located features than this at test time: no grasp (say so, do not guess).
    Chosen on the real-frame benchmark's development sources (see the README)."""
    min_records: int = 3
    locate_at: str = "image"
    """Where a feature's single path ends: 'image' (the paper) or an early layer's name
    (its units' receptive-field centres carry the gradient weights; cheaper)."""
    locate_by: str = "mean"
    """Where in its gradient map a feature is located (``features.tracing.LocateRule``):
    'mean' (the paper's gradient-weighted mean), 'peak' (the smoothed gradient's maximum),
    'top' (the mean of the strongest pixels) or 'edge' (the mean over the object's
    silhouette and creases)."""
    locate_top_fraction: float = 0.05
    """Share (0..1] of the in-mask pixels with a positive gradient that 'top' keeps."""
    locate_edge_px: int = 3
    """Half width (crop pixels) of the silhouette and crease band that 'edge' keeps."""
    anchor: bool = True
    """Whether the model learns where its grasp points lie on the object's observed extent
    and prediction moves the voted points there (``features.anchoring``); False: the
    paper's vote alone. Chosen on the development renders (see the README)."""
    hand_anchor: str = "prefer-tips"
    """Where learning anchors the hand frame along each axis
    (``features.anchoring.learn_anchors``): 'prefer-tips', on the anchored tips' midpoint
    unless an anchor on the object's extent fits the demonstrations clearly better
    (``anchoring.HAND_TIPS_TOLERANCE``: the fingers hold the hand, so on a box of another
    height or depth than the training boxes the hand moves with its tips); 'tips', on the
    tips always; 'any', whichever anchor fits best (the object's table, top, near or far
    end, or the tips; before this option). Chosen on the development renders (see the
    README)."""
    parent_unit: str = "consensus"
    """Where a hierarchical feature's path starts at prediction: its conv-5 parent's unit
    (``features.tracing.consensus_unit``). 'max': the parent filter's strongest unit in the
    mask (the paper); 'consensus': where the mask may hold several objects
    (``Segmentation.one_object`` False), the strongest unit of the parent's response
    weighted by how much all the model's conv-5 filters respond there (their geometric
    mean), so that the path starts on the object the model's filters agree on, not on
    another that excites the parent, or some of the filters, alone; on one object's mask,
    the max, as in learning (whose demonstrations hold one object). Chosen on the
    development renders (see the README)."""

    def locate_rule(self) -> LocateRule:
        """The ``LocateRule`` of ``locate_by`` and its parameters."""
        return LocateRule(
            by=self.locate_by, top_fraction=self.locate_top_fraction, edge_px=self.locate_edge_px
        )


@dataclass
class EffectorModel:
    """Kept features of one end effector and their per-demonstration grasp offsets."""

    features: list[tuple[int, ...]]
    """Feature keys: (f5,), (f5, f4), (f5, f4, f3), or ('L', layer, filter) for individual
    filters (encoded as (-layer, filter))."""
    offsets_T: np.ndarray
    """(F, R, 3) offsets feature → end effector in the table frame (NaN: not located)."""
    variance: np.ndarray
    """(F,) mean squared deviation of the offsets (m^2)."""


@dataclass
class GraspModel:
    """A trained model for one grasp type."""

    method: str
    """The learning strategy that made it (``features.learning.STRATEGIES``)."""
    object_type: str
    backbone: str
    roles: tuple[str, str, str]
    config: FeatureConfig
    conv5: list[int]
    tree: dict[str, list[int]]
    """'f5' → its conv-4 children; 'f5/f4' → its conv-3 children."""
    effectors: dict[str, EffectorModel]
    training_records: list[str] = field(default_factory=list)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    posture: HandPosture | None = None
    """How the demonstrations held the hand (for the robot's pre-shape), or None."""
    conv5_reference: list[float] | None = None
    """Mean over the demonstrations of each ``conv5`` filter's max in-mask response (the
    scale of ``conv5_score``); None in models saved before it existed."""
    voting: str = "mean"
    """How the fired features' votes make a grasp point (one of ``VOTING``): 'mean', the
    response-weighted mean of all votes (paper Section IV-C); 'strongest', the votes of
    the single strongest feature alone (the conv5-max comparison of Table II). Set by the
    learning strategy; not stored in model files (the method determines it)."""
    anchors: Anchors | None = None
    """Where the demonstrated points lay on the object's extent (``features.anchoring``),
    or None: the vote is used as it is (``FeatureConfig.anchor`` off, or older models)."""


@dataclass
class HandPosture:
    """The demonstrations' hand, summarised for pre-shaping a robot hand.

    ``R_GH`` is the mean hand orientation in the grasp frame G of the thumb and index tips
    (``grasp_frame``), so that at test time the predicted tips give the hand's orientation;
    ``q_hand`` is the mean of each hand joint (``drake_hiergrasp.robot.r2.HAND_JOINTS``).
    """

    R_GH: np.ndarray
    q_hand: np.ndarray
    p_GH: np.ndarray | None = None
    """Mean position of the hand frame's origin in G, from the midpoint of the tips (m);
    None in models saved before it existed."""


@dataclass
class Vote:
    """One fired feature at test time and the grasp-point votes it casts."""

    feature: tuple[int, ...]
    response: float
    p_C: np.ndarray
    """Feature position (camera frame)."""
    votes_C: np.ndarray
    """(R, 3) grasp-point votes, one per stored offset."""
    uv: np.ndarray | None = None


@dataclass
class GraspPrediction:
    """Grasp points of one frame (camera frame C; world W via the frame's X_WC)."""

    points_C: dict[str, np.ndarray]
    votes: dict[str, list[Vote]]
    perception: Perception | None = None
    anchor_shift_C: dict[str, np.ndarray] | None = None
    """How far anchoring moved each voted point (``features.anchoring``; None: not
    anchored)."""

    def points_W(self, X_WC) -> dict[str, np.ndarray]:
        return {k: X_WC.multiply(v) for k, v in self.points_C.items()}


def grasp_frame(p_T: np.ndarray, p_I: np.ndarray, up: np.ndarray) -> np.ndarray:
    """R of the grasp frame G: x from the thumb tip to the index tip, made horizontal
    (perpendicular to ``up``), z up, y = z × x."""
    up = up / np.linalg.norm(up)
    x = (p_I - p_T) - ((p_I - p_T) @ up) * up
    n = np.linalg.norm(x)
    if n < 1e-6:
        raise LearningError("thumb and index tips coincide: the grasp frame is undefined")
    x /= n
    return np.stack([x, np.cross(up, x), up], axis=1)


def mean_rotation(Rs: Sequence[np.ndarray]) -> np.ndarray:
    """Chordal L2 mean of rotation matrices (projection of their mean onto SO(3))."""
    U, _, Vt = np.linalg.svd(np.mean(Rs, axis=0))
    D = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
    return U @ D @ Vt


def hand_posture(records: Sequence, R_CT: Sequence[np.ndarray]) -> HandPosture | None:
    """The mean demonstrated hand (None when the records carry no R2 hand pose)."""
    R_GH, q, p_GH = [], [], []
    for r, R in zip(records, R_CT):
        if HAND_FRAME not in r.X_CF or not set(HAND_JOINTS) <= set(r.joint_names):
            return None
        R_CG = grasp_frame(r.p_CT, r.p_CI, R[:, 2])
        R_GH.append(R_CG.T @ np.asarray(r.X_CF[HAND_FRAME])[:3, :3])
        p_GH.append(R_CG.T @ (np.asarray(r.p_CH) - (np.asarray(r.p_CT) + r.p_CI) / 2))
        by_name = dict(zip(r.joint_names, r.q))
        q.append([by_name[n] for n in HAND_JOINTS])
    return HandPosture(mean_rotation(R_GH), np.mean(q, axis=0), np.mean(p_GH, axis=0))


def table_rotation(perception: Perception) -> np.ndarray:
    """R_CT: the table frame T in the camera frame (z = table normal, x = view along it)."""
    up = perception.segmentation.up_C
    x = np.array([0.0, 0.0, 1.0]) - up[2] * up
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(up, x), up], axis=1)


def check_backbone(model: GraspModel, backbone: Backbone) -> None:
    """Raises ``LearningError`` unless ``backbone`` is the one the model was trained with
    (name and conv-3/4/5 roles)."""
    if backbone.name != model.backbone or tuple(backbone.roles) != tuple(model.roles):
        raise LearningError(
            f"the model was trained with backbone {model.backbone} {model.roles}, not "
            f"{backbone.name} {tuple(backbone.roles)}"
        )
