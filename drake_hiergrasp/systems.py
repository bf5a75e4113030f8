"""The perception pipeline as Drake LeafSystems, each a thin adapter over the package's code.

Data flow::

    RgbdSensor or RgbdPlayback ──color, depth, camera pose, camera info──▶ MaskedCnnPerceiver
      ──perception──▶ HierarchicalFeatureLocator ──features──▶ GraspPointGenerator ──targets──▶
    SequencedGraspController (drake_hiergrasp.control.grasp_controller)

    (the point-cloud approach: MaskedCnnPerceiver ──perception──▶ PointCloudGraspGenerator)

Perception is expensive, so nothing here runs per time step: every output is computed only
when something pulls on it, and the controller pulls once, when the trial starts (or when
asked to re-plan), then keeps its targets. Failures (an empty frame, no table, no features)
travel down the ports as values with a reason, so a trial ends with that reason rather than
a crash.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import CameraInfo, ImageDepth32F, ImageRgba8U

from drake_hiergrasp.control.grasp_controller import GraspTargets
from drake_hiergrasp.control.sequencer import Obstacle
from drake_hiergrasp.errors import FrameError, LearningError
from drake_hiergrasp.features.anchoring import anchor_perceived
from drake_hiergrasp.features.model import GraspModel, Vote, grasp_frame
from drake_hiergrasp.features.prediction import grasp_points, locate_votes
from drake_hiergrasp.features.tracing import Tracer
from drake_hiergrasp.perception.backbones import Backbone
from drake_hiergrasp.perception.masked_cnn import Perception, PerceptionConfig, perceive
from drake_hiergrasp.sensing.frame import RgbdFrame


@dataclass
class PerceptionOutput:
    """The perceiver's output: the masked forward pass, or why there is none."""

    perception: Perception | None = None
    error: str = ""


@dataclass
class LocatedFeatures:
    """The locator's output: per end effector, the features that fired (camera frame C)
    and the camera pose to take them to the world; or why there are none."""

    votes: dict[str, list[Vote]] = field(default_factory=dict)
    X_WC: RigidTransform = field(default_factory=RigidTransform)
    up_C: np.ndarray = field(default_factory=lambda: np.array([0.0, -1.0, 0.0]))
    """The table's normal in C (from the perceiver's plane fit)."""
    error: str = ""
    perception: Perception | None = None
    """The perceived frame the features were located in (for ``features.anchoring``)."""

    def positions_W(self) -> dict[str, np.ndarray]:
        """(F, 3) world positions of the fired features, per end effector."""
        return {
            e: np.array([self.X_WC.multiply(v.p_C) for v in vs]).reshape(-1, 3)
            for e, vs in self.votes.items()
        }


def frame_from_images(
    color: ImageRgba8U, depth: ImageDepth32F, X_WC: RigidTransform, info: CameraInfo
) -> RgbdFrame:
    """An ``RgbdFrame`` from Drake's image types (depth 0 or inf → NaN: no return)."""
    d = np.array(depth.data[:, :, 0], dtype=np.float32)
    d[~np.isfinite(d) | (d <= 0)] = np.nan
    return RgbdFrame(np.array(color.data[:, :, :3]), d, info.intrinsic_matrix(), X_WC)


class RgbdPlayback(LeafSystem):
    """Replays a recorded frame (a dataset record's, or a real camera's) through the ports
    the perceiver reads from Drake's ``RgbdSensor``.

    Output ports: ``color_image`` (ImageRgba8U), ``depth_image_32f`` (ImageDepth32F, metres,
    +inf where there is no return), ``camera_pose`` (RigidTransform X_WC), ``camera_info``
    (CameraInfo).
    """

    def __init__(self, frame: RgbdFrame):
        super().__init__()
        h, w = frame.depth.shape
        color = ImageRgba8U(w, h)
        color.mutable_data[:, :, :3] = frame.color
        color.mutable_data[:, :, 3] = 255
        depth = ImageDepth32F(w, h)
        depth.mutable_data[:, :, 0] = np.where(np.isfinite(frame.depth), frame.depth, np.inf)
        K = frame.K
        info = CameraInfo(w, h, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        for name, value in (
            ("color_image", color),
            ("depth_image_32f", depth),
            ("camera_pose", frame.X_WC),
            ("camera_info", info),
        ):
            self.DeclareAbstractOutputPort(
                name,
                lambda v=value: AbstractValue.Make(v),
                lambda context, out, v=value: out.set_value(v),
            )


class MaskedCnnPerceiver(LeafSystem):
    """Table plane (RANSAC), object mask and the masked CNN forward pass of one frame.

    Input ports: ``color_image`` (ImageRgba8U), ``depth_image_32f`` (ImageDepth32F),
    ``camera_pose`` (RigidTransform X_WC), ``camera_info`` (CameraInfo).
    Output ports: ``perception`` (``PerceptionOutput``: masked activations, mask, the
    crop's points, or an error), ``point_cloud`` (Drake ``PointCloud`` of the object's
    points in the world frame; empty on error).
    """

    def __init__(self, backbone: Backbone, config: PerceptionConfig | None = None):
        super().__init__()
        self.backbone = backbone
        self.config = config or PerceptionConfig()
        self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U()))
        self.DeclareAbstractInputPort("depth_image_32f", AbstractValue.Make(ImageDepth32F()))
        self.DeclareAbstractInputPort("camera_pose", AbstractValue.Make(RigidTransform()))
        self.DeclareAbstractInputPort(
            "camera_info", AbstractValue.Make(CameraInfo(2, 2, 1.0, 1.0, 0.5, 0.5))
        )
        self._perception = self.DeclareAbstractOutputPort(
            "perception", lambda: AbstractValue.Make(PerceptionOutput()), self._calc
        )
        self.DeclareAbstractOutputPort(
            "point_cloud", lambda: AbstractValue.Make(PointCloud()), self._calc_cloud
        )

    def frame(self, context) -> RgbdFrame:
        ports = [self.GetInputPort(n) for n in self._input_names()]
        return frame_from_images(*(p.Eval(context) for p in ports))

    @staticmethod
    def _input_names():
        return ("color_image", "depth_image_32f", "camera_pose", "camera_info")

    def _calc(self, context, output):
        try:
            p = perceive(self.frame(context), self.backbone, self.config)
            output.set_value(PerceptionOutput(p))
        except FrameError as e:
            output.set_value(PerceptionOutput(None, f"perception failed: {e}"))

    def _calc_cloud(self, context, output):
        out = self._perception.Eval(context)
        cloud = PointCloud(0, Fields(BaseField.kXYZs))
        if out.perception is not None:
            pts = object_points_W(out.perception)
            cloud = PointCloud(len(pts), Fields(BaseField.kXYZs))
            cloud.mutable_xyzs()[:] = pts.T
        output.set_value(cloud)


def object_points_W(p: Perception) -> np.ndarray:
    """(N, 3) world points of the object (the undilated mask above the table)."""
    f = p.frame
    rows, cols = np.nonzero(p.segmentation.raw_mask & np.isfinite(f.depth))
    z = f.depth[rows, cols].astype(float)
    K = f.K
    p_C = np.stack([(cols - K[0, 2]) / K[0, 0] * z, (rows - K[1, 2]) / K[1, 1] * z, z], 1)
    return f.X_WC.multiply(p_C.T).T


def object_obstacle(p: Perception, *tips_W: np.ndarray) -> Obstacle | None:
    """The perceived object as the guarded descent sees it (``Obstacle``): its observed
    points with the grasp's tip targets, which lie on its far sides where the camera sees
    no surface."""
    pts = object_points_W(p)
    if tips_W:
        pts = np.concatenate([pts, np.asarray(tips_W, float).reshape(-1, 3)])
    return Obstacle.around(pts)


class HierarchicalFeatureLocator(LeafSystem):
    """Traces a trained model's hierarchical features on the perceived frame.

    Input port: ``perception`` (``PerceptionOutput``).
    Output port: ``features`` (``LocatedFeatures``: per end effector, each fired feature's
    tuple, response and 3D position, with its grasp-point votes).
    """

    def __init__(self, model: GraspModel, backbone: Backbone):
        super().__init__()
        self.model, self.backbone = model, backbone
        self._perception = self.DeclareAbstractInputPort(
            "perception", AbstractValue.Make(PerceptionOutput())
        )
        self.DeclareAbstractOutputPort(
            "features", lambda: AbstractValue.Make(LocatedFeatures()), self._calc
        )

    def _calc(self, context, output):
        out = self._perception.Eval(context)
        if out.perception is None:
            output.set_value(LocatedFeatures(error=out.error or "nothing perceived"))
            return
        p = out.perception
        cfg = self.model.config
        tracer = Tracer(self.backbone, p, locate_at=cfg.locate_at, rule=cfg.locate_rule())
        votes = locate_votes(self.model, self.backbone, tracer)
        tracer.release()
        output.set_value(LocatedFeatures(votes, p.frame.X_WC, p.segmentation.up_C, "", p))


class GraspPointGenerator(LeafSystem):
    """Votes of the located features → targets for the hand frame, thumb tip and index tip.

    The hand's preferred orientation comes from the predicted tips and the model's
    demonstrated hand posture (``HandPosture``), as does the hand's pre-shape.

    Input port: ``features`` (``LocatedFeatures``).
    Output port: ``targets`` (``GraspTargets``, world frame; ``ok`` False with a reason when
    too few features fired: "no grasp found").
    """

    def __init__(self, model: GraspModel, hand_from_tips: float = 0.0):
        """``hand_from_tips``: see ``targets_with_posture``."""
        super().__init__()
        self.model = model
        self.hand_from_tips = hand_from_tips
        self._features = self.DeclareAbstractInputPort(
            "features", AbstractValue.Make(LocatedFeatures())
        )
        self.DeclareAbstractOutputPort(
            "targets", lambda: AbstractValue.Make(GraspTargets.none("")), self._calc
        )

    def _calc(self, context, output):
        feats = self._features.Eval(context)
        if feats.error:
            output.set_value(GraspTargets.none(feats.error, "hier-feat"))
            return
        try:
            points = grasp_points(self.model, feats.votes)
        except LearningError as e:
            output.set_value(GraspTargets.none(f"no features: {e}", "hier-feat"))
            return
        if self.model.anchors is not None and feats.perception is not None:
            # As ``predict`` does: the vote moved onto the object's observed extent.
            points = anchor_perceived(points, feats.perception, self.model.anchors).points_C
        X = feats.X_WC
        p_WT, p_WI = X.multiply(points["thumb_tip"]), X.multiply(points["index_tip"])
        targets = targets_with_posture(
            self.model,
            X.multiply(points["hand_frame"]),
            p_WT,
            p_WI,
            "hier-feat",
            self.hand_from_tips,
        )
        if feats.perception is not None:
            targets.obstacle = object_obstacle(feats.perception, p_WT, p_WI)
        output.set_value(targets)


def targets_with_posture(
    model: GraspModel, p_WH, p_WT, p_WI, source: str, hand_from_tips: float = 0.0
) -> GraspTargets:
    """Grasp targets, with the hand orientation and pre-shape of the model's posture.

    ``hand_from_tips`` in [0, 1] blends the hand-frame target (from its own conv-4
    features) with the hand position that the predicted tips imply through the
    demonstrations' mean hand placement (``HandPosture.p_GH``): 0 is the paper's hand
    target, 1 the tips' alone."""
    R_WH = q = None
    if model.posture is not None:
        R_WG = grasp_frame(p_WT, p_WI, np.array([0.0, 0.0, 1.0]))
        R_WH = R_WG @ model.posture.R_GH
        q = np.asarray(model.posture.q_hand, float)
        if hand_from_tips > 0 and model.posture.p_GH is not None:
            from_tips = (np.asarray(p_WT) + p_WI) / 2 + R_WG @ model.posture.p_GH
            p_WH = (1 - hand_from_tips) * np.asarray(p_WH) + hand_from_tips * from_tips
    return GraspTargets(p_WH, p_WT, p_WI, R_WH, q, source=source)


class PointCloudGraspGenerator(LeafSystem):
    """The paper's point-cloud approach: the hand placed so that the object's point-cloud
    centre is at the centre of the hand's grasp (midway between its thumb and index tips).

    The hand is turned and pre-shaped as the model's demonstrations held it (``posture``),
    its grasp axis along the camera's horizontal viewing direction; the thumb and index
    targets are where the tips of that hand lie, centred on the cloud's centre. Only the
    positions differ from ``GraspPointGenerator``'s.

    Input port: ``perception`` (``PerceptionOutput``).
    Output port: ``targets`` (``GraspTargets``).
    """

    def __init__(self, model: GraspModel, tips_H: dict[str, np.ndarray]):
        """``tips_H``: thumb ('T') and index ('I') tip positions in the hand frame H with
        the hand in the model's pre-shape (``hand_tips_in_hand_frame``)."""
        super().__init__()
        self.model = model
        self.tips_H = tips_H
        self._perception = self.DeclareAbstractInputPort(
            "perception", AbstractValue.Make(PerceptionOutput())
        )
        self.DeclareAbstractOutputPort(
            "targets", lambda: AbstractValue.Make(GraspTargets.none("")), self._calc
        )

    def _calc(self, context, output):
        out = self._perception.Eval(context)
        if out.perception is None:
            output.set_value(GraspTargets.none(out.error or "nothing perceived", "point-cloud"))
            return
        pts = object_points_W(out.perception)
        if len(pts) < 20:
            output.set_value(GraspTargets.none("no object points above the table", "point-cloud"))
            return
        c = pts.mean(axis=0)
        X_WC = out.perception.frame.X_WC
        view = c - X_WC.translation()
        view[2] = 0.0
        view /= np.linalg.norm(view)
        T_H, I_H = self.tips_H["T"], self.tips_H["I"]
        # The grasp frame G of the hand's own tips, then G's x along the view direction.
        R_HG = grasp_frame(T_H, I_H, self.model.posture.R_GH.T @ np.array([0, 0, 1.0]))
        R_WG = grasp_frame(np.zeros(3), view, np.array([0.0, 0.0, 1.0]))
        R_WH = R_WG @ R_HG.T
        center_H = (T_H + I_H) / 2
        p_WH = c - R_WH @ center_H
        p_WT, p_WI = p_WH + R_WH @ T_H, p_WH + R_WH @ I_H
        output.set_value(
            GraspTargets(
                p_WH,
                p_WT,
                p_WI,
                R_WH,
                np.asarray(self.model.posture.q_hand, float),
                source="point-cloud",
                obstacle=object_obstacle(out.perception, p_WT, p_WI),
            )
        )
