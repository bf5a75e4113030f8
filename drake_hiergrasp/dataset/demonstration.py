"""Demonstrated grasps: the paper's grasp rules, solved by inverse kinematics on our R2.

Paper Section V: "For cuboid objects, we adjust the thumb tip and index finger tip to the
front and back faces of the cuboid and about 3cm away from the left edge of the face. For
cylindrical objects, we adjust the thumb tip and index finger to perform an enveloping grasp
on the object." Fig. 8: the cylinder is grasped from its right side. We have no robot to
adjust by hand, so ``grasp_targets`` turns the rule into thumb- and index-tip targets in the
world (front, back, left and right as seen from the head camera) and
``DemonstrationSolver`` finds an R2 configuration reaching them with no penetration of the
object or the table, within joint limits, by Drake's ``InverseKinematics``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import (
    AddMultibodyPlantConstraints,
    InverseKinematics,
)
from pydrake.solvers import SnoptSolver, Solve

from drake_hiergrasp.robot.r2 import (
    ARM_READY_POSE,
    HAND_FRAME,
    INDEX_TIP,
    PALM_CENTER_H,
    THUMB_TIP,
)
from drake_hiergrasp.scene.objects import ObjectSpec


@dataclass
class GraspRule:
    """Parameters of the demonstrated grasps (paper Section V). Lengths in metres."""

    cuboid_edge_offset: float = 0.03
    """Thumb and index tips this far from the left edge (as seen from the camera) of the
    front and back faces."""
    cuboid_contact_height: float = 0.6
    """Contact height as a fraction of the cuboid's height above the table."""
    cylinder_contact_height: float = 0.55
    """Contact height as a fraction of the cylinder's height above the table."""
    cylinder_wrap_deg: float = 105.0
    """Thumb and index tips this far round the cylinder from its right side (toward the
    camera for the thumb, away from it for the index). Beyond 90 deg the tips are on the
    far half and pull the cylinder into the palm: an enveloping grasp. With the tips on
    the palm's half (below 90 deg) all contact forces push the cylinder out of the hand,
    and fewer demonstrated grasps hold."""
    cuboid_palm_gap: float = 0.03
    """Palm centre this far outside the cuboid's left face (m)."""
    cuboid_palm_angle_deg: float = 30.0
    """Largest angle between the palm's normal and the direction into the left face."""
    cylinder_palm_gap: float = 0.025
    """Palm centre this far outside the cylinder's surface (m)."""
    palm_tolerance: float = 0.015
    """Allowed offset of the palm centre from its target (m, per axis)."""
    cylinder_palm_angle_deg: float = 30.0
    """Largest angle between the palm's normal and the direction to the cylinder."""
    tip_gap: tuple[float, float] = (-0.001, 0.0045)
    """Allowed distance of a tip point outside the surface it touches."""
    tip_tangential_tolerance: float = 0.004
    """Allowed tip offset along the surface from the target point."""
    min_clearance: float = -0.0015
    """Lower bound on the signed distance between R2 and the object or the table (a
    fingertip may press 1.5 mm into a surface, as a soft fingertip would)."""
    kinematic_candidates: int = 8
    """Initial guesses for the fast kinematic-only IK."""
    attempts: int = 3
    """Full IK solves (with non-penetration), from the best kinematic candidates."""


@dataclass
class DemonstrationTargets:
    """World-frame targets of one demonstrated grasp."""

    grasp_type: str
    p_WT: np.ndarray
    """Thumb-tip target."""
    p_WI: np.ndarray
    """Index-tip target."""
    n_WT: np.ndarray
    """Outward surface normal at the thumb target."""
    n_WI: np.ndarray
    """Outward surface normal at the index target."""
    approach_W: np.ndarray
    """Horizontal direction from the object toward where the hand should be."""
    palm_W: np.ndarray | None = None
    """Where the palm centre should be, or None."""
    palm_angle_deg: float = 75.0
    """Largest angle between the palm's normal and -approach_W."""


def _horizontal(v: np.ndarray) -> np.ndarray:
    v = np.array([v[0], v[1], 0.0])
    return v / np.linalg.norm(v)


def grasp_targets(
    spec: ObjectSpec,
    X_WO: RigidTransform,
    X_WC: RigidTransform,
    table_top_z: float,
    rule: GraspRule | None = None,
) -> DemonstrationTargets:
    """The paper's grasp rule for one resting object, as thumb and index tip targets.

    Front and back are the vertical faces of the cuboid nearest and farthest from the
    camera; left and right are the image's left and right (the camera's -x and +x).
    """
    rule = rule or GraspRule()
    c = X_WO.translation()
    to_camera = _horizontal(X_WC.translation() - c)
    image_left = _horizontal(-X_WC.rotation().matrix()[:, 0])
    if spec.grasp_type == "cuboid":
        R = X_WO.rotation().matrix()
        half = spec.half_extents()
        # The object axes that lie horizontal (the resting pose is axis-aligned with up).
        vertical = int(np.argmax(np.abs(R[2, :])))
        height = 2 * half[vertical]
        horizontal = [i for i in range(3) if i != vertical]
        # Front face: the horizontal axis (with sign) most aligned with the camera.
        scores = [(abs(R[:, i] @ to_camera), i) for i in horizontal]
        i_front = max(scores)[1]
        i_side = [i for i in horizontal if i != i_front][0]
        n_front = R[:, i_front] * np.sign(R[:, i_front] @ to_camera)
        e_left = R[:, i_side] * np.sign(R[:, i_side] @ image_left)
        depth, width = half[i_front], half[i_side]
        z = table_top_z + rule.cuboid_contact_height * height
        along = e_left * (width - rule.cuboid_edge_offset)
        p_T = c + n_front * depth + along
        p_I = c - n_front * depth + along
        p_T[2] = p_I[2] = z
        # A consistent pinch across the left edge: the palm beside the left face.
        palm = (p_T + p_I) / 2 + e_left * (rule.cuboid_edge_offset + rule.cuboid_palm_gap)
        return DemonstrationTargets(
            "cuboid", p_T, p_I, n_front, -n_front, e_left, palm, rule.cuboid_palm_angle_deg
        )
    if spec.grasp_type == "cylinder":
        radius, height = spec.half_extents()[0], 2 * spec.half_extents()[2]
        right = -image_left
        toward_cam = _horizontal(to_camera - (to_camera @ right) * right)
        a = np.radians(rule.cylinder_wrap_deg)
        n_T = np.cos(a) * right + np.sin(a) * toward_cam
        n_I = np.cos(a) * right - np.sin(a) * toward_cam
        z = table_top_z + rule.cylinder_contact_height * height
        p_T = c + radius * n_T
        p_I = c + radius * n_I
        p_T[2] = p_I[2] = z
        # Enveloping: the palm against the cylinder's right side, at the contact height.
        palm = c + (radius + rule.cylinder_palm_gap) * right
        palm[2] = z
        return DemonstrationTargets(
            "cylinder", p_T, p_I, n_T, n_I, right, palm, rule.cylinder_palm_angle_deg
        )
    raise ValueError(
        f"object '{spec.name}' is a {spec.grasp_type}: demonstrations exist "
        "only for cuboids and cylinders"
    )


@dataclass
class Demonstration:
    """The result of solving a demonstration."""

    success: bool
    q: np.ndarray
    """Full plant positions of the IK plant (R2 only: objects are welded)."""
    attempts: int
    """Number of IK solves tried (1 = the first try succeeded)."""
    min_distance: float
    """Smallest signed distance (m) between R2 and the object or the table."""
    tip_errors: tuple[float, float] = (np.nan, np.nan)
    """Distance of the thumb and index tips from their targets (m)."""
    notes: list[str] = field(default_factory=list)


class DemonstrationSolver:
    """Solves grasp demonstrations by IK in a scene whose objects are welded in place.

    ``scene`` must come from ``build_scene(..., weld_objects=True)`` and ``diagram`` /
    ``context`` from building it, so that distance queries see the scene geometry.
    """

    def __init__(
        self,
        scene,
        diagram,
        context,
        rule: GraspRule | None = None,
        seed: int = 0,
        warm_starts: dict | None = None,
    ):
        self.scene = scene
        self.plant = scene.plant
        self.rule = rule or GraspRule()
        self.diagram = diagram
        self.context = context
        self.plant_context = self.plant.GetMyMutableContextFromRoot(context)
        self.rng = np.random.default_rng(seed)
        plant = self.plant
        self.T = plant.GetFrameByName(THUMB_TIP)
        self.I = plant.GetFrameByName(INDEX_TIP)
        self.H = plant.GetFrameByName(HAND_FRAME)
        self.arm = scene.r2.arm_position_indices()
        self.hand = scene.r2.hand_position_indices()
        self.q_nominal = plant.GetPositions(plant.CreateDefaultContext())
        self.q_nominal[self.arm] = ARM_READY_POSE
        # Half-open hand, thumb swung toward the palm: a natural pre-shape.
        for name, value in (
            ("left_thumb_joint0", -0.7),
            ("left_thumb_joint1", 0.5),
            ("left_thumb_joint2", 0.3),
            ("left_thumb_joint3", 0.3),
            ("left_index_joint1", 0.4),
            ("left_index_joint2", 0.3),
            ("left_index_joint3", 0.3),
            ("left_middle_joint1", 0.4),
            ("left_middle_joint2", 0.3),
            ("left_middle_joint3", 0.3),
            ("left_ring_joint0", 0.6),
            ("left_ring_joint1", 0.6),
            ("left_ring_joint2", 0.6),
            ("left_little_joint0", 0.6),
            ("left_little_joint1", 0.6),
            ("left_little_joint2", 0.6),
        ):
            self.q_nominal[plant.GetJointByName(name).position_start()] = value
        # Last successful configuration per grasp type; share the dict between solvers.
        self._warm = warm_starts if warm_starts is not None else {}
        self.lower = plant.GetPositionLowerLimits()
        self.upper = plant.GetPositionUpperLimits()

    def _tip_box(self, ik, frame, p, n):
        """Tip point within tip_gap outside the surface along n, within a tangential box."""
        rule = self.rule
        # A frame A at p with z along n: bounds are expressed there.
        z = n / np.linalg.norm(n)
        x = np.cross([0, 0, 1.0], z)
        if np.linalg.norm(x) < 1e-6:
            x = np.array([1.0, 0, 0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        from pydrake.math import RotationMatrix

        X_WA = RigidTransform(RotationMatrix(np.stack([x, y, z], axis=1)), p)
        t = rule.tip_tangential_tolerance
        ik.AddPositionConstraint(
            frame,
            np.zeros(3),
            self.plant.world_frame(),
            X_WA,
            np.array([-t, -t, rule.tip_gap[0]]),
            np.array([t, t, rule.tip_gap[1]]),
        )

    def _initial_guess(self, attempt: int) -> np.ndarray:
        q = self.q_nominal.copy()
        if attempt > 0:
            scale = min(1.0, 0.25 * attempt)
            span = np.minimum(self.upper - self.lower, 2 * np.pi)
            noise = self.rng.uniform(-0.5, 0.5, len(q)) * span * scale
            idx = self.arm + self.hand
            q[idx] = np.clip(q[idx] + noise[idx], self.lower[idx], self.upper[idx])
        return q

    def _pregrasp(self, targets: DemonstrationTargets, guess: np.ndarray) -> np.ndarray:
        """A quick guess: the palm centre beside the contact points, facing the object."""
        plant = self.plant
        ik = InverseKinematics(plant, self.plant_context, with_joint_limits=True)
        q = ik.q()
        if targets.palm_W is not None:
            p_mid = targets.palm_W
        else:
            p_mid = (targets.p_WT + targets.p_WI) / 2 + 0.06 * targets.approach_W
        ik.AddPositionConstraint(
            self.H, PALM_CENTER_H, plant.world_frame(), p_mid - 0.02, p_mid + 0.02
        )
        self._palm_faces_object(ik, targets, 30.0)
        fixed = self.hand
        ik.prog().AddBoundingBoxConstraint(guess[fixed], guess[fixed], q[fixed])
        ik.prog().AddQuadraticErrorCost(np.eye(len(q)) * 0.01, self.q_nominal, q)
        ik.prog().SetInitialGuess(q, guess)
        result = Solve(ik.prog())
        return result.GetSolution(q) if result.is_success() else guess

    def _palm_faces_object(self, ik, targets: DemonstrationTargets, angle_deg: float) -> None:
        """The palm's normal (its +z, toward which the fingers curl) within ``angle_deg``
        of the direction from the hand into the object."""
        ik.AddAngleBetweenVectorsConstraint(
            self.H,
            np.array([0, 0, 1.0]),
            self.plant.world_frame(),
            -targets.approach_W,
            0.0,
            np.radians(angle_deg),
        )

    def _program(self, targets: DemonstrationTargets, collisions: bool):
        plant = self.plant
        ik = InverseKinematics(plant, self.plant_context, with_joint_limits=True)
        q = ik.q()
        prog = ik.prog()
        AddMultibodyPlantConstraints(plant, q, prog, self.plant_context)
        self._tip_box(ik, self.T, targets.p_WT, targets.n_WT)
        self._tip_box(ik, self.I, targets.p_WI, targets.n_WI)
        self._palm_faces_object(ik, targets, targets.palm_angle_deg)
        if targets.palm_W is not None:
            t = self.rule.palm_tolerance
            ik.AddPositionConstraint(
                self.H, PALM_CENTER_H, plant.world_frame(), targets.palm_W - t, targets.palm_W + t
            )
        if collisions:
            # A feasibility problem: the kinematic solution already carries the posture.
            ik.AddMinimumDistanceLowerBoundConstraint(self.rule.min_clearance, 0.01)
        else:
            prog.AddQuadraticErrorCost(np.eye(len(q)) * 0.01, self.q_nominal, q)
        return prog, q

    def solve(self, targets: DemonstrationTargets) -> Demonstration:
        """An R2 configuration satisfying the grasp rule, or ``success=False``.

        The kinematic part alone (tips and palm direction) solves in milliseconds, so it is
        solved from several initial guesses (the last success for this grasp type, a
        pre-grasp, randomised postures); the candidates are ranked by how little they
        penetrate the scene, and the non-penetration constraint is added starting from the
        best ones. ``attempts`` counts those full solves.
        """
        rule = self.rule
        candidates = []
        guesses = []
        if targets.grasp_type in self._warm:
            guesses.append(self._warm[targets.grasp_type])
        guesses.append(self._pregrasp(targets, self.q_nominal))
        for k in range(1, rule.kinematic_candidates):
            guesses.append(self._pregrasp(targets, self._initial_guess(k)))
        for guess in guesses:
            prog, q = self._program(targets, collisions=False)
            prog.SetInitialGuess(q, guess)
            result = Solve(prog)
            if result.is_success():
                q_kin = result.GetSolution(q)
                self.plant.SetPositions(self.plant_context, q_kin)
                candidates.append((self.min_distance(), len(candidates), q_kin))
        candidates.sort(key=lambda c: (-c[0], c[1]))
        last_q = candidates[0][2] if candidates else self.q_nominal
        for attempt, (_, _, q_kin) in enumerate(candidates[: rule.attempts]):
            prog, q = self._program(targets, collisions=True)
            prog.SetInitialGuess(q, q_kin)
            # A good start converges in tens of iterations; cap the hopeless ones.
            prog.SetSolverOption(SnoptSolver.id(), "Major iterations limit", 150)
            result = Solve(prog)
            last_q = result.GetSolution(q)
            if result.is_success():
                self._warm[targets.grasp_type] = last_q.copy()
                return self._finish(targets, last_q, attempt + 1)
        demo = self._finish(targets, last_q, max(1, min(len(candidates), rule.attempts)))
        demo.success = False
        demo.notes.append(
            "IK found no configuration satisfying the grasp rule"
            if candidates
            else "the grasp targets are out of reach"
        )
        return demo

    def _finish(self, targets: DemonstrationTargets, q: np.ndarray, attempts: int) -> Demonstration:
        plant = self.plant
        plant.SetPositions(self.plant_context, q)
        p_T = self.T.CalcPoseInWorld(self.plant_context).translation()
        p_I = self.I.CalcPoseInWorld(self.plant_context).translation()
        return Demonstration(
            success=True,
            q=q.copy(),
            attempts=attempts,
            min_distance=self.min_distance(),
            tip_errors=(
                float(np.linalg.norm(p_T - targets.p_WT)),
                float(np.linalg.norm(p_I - targets.p_WI)),
            ),
        )

    def min_distance(self) -> float:
        """Smallest signed distance between R2's geometry and anything else, at the
        context's current configuration (m; negative = penetration)."""
        query = self.plant.get_geometry_query_input_port().Eval(self.plant_context)
        inspector = query.inspector()
        robot = set(self.plant.GetBodyIndices(self.scene.r2.model))
        best = np.inf
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(0.05):
            a = self.plant.GetBodyFromFrameId(inspector.GetFrameId(pair.id_A)).index()
            b = self.plant.GetBodyFromFrameId(inspector.GetFrameId(pair.id_B)).index()
            if (a in robot) != (b in robot):
                best = min(best, pair.distance)
        return float(best)
