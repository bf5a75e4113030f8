"""The sequenced grasp controller: arm φ|conv-4 → hand φ|conv-3 → close → lift.

Paper Section IV-C, in the spirit of the control basis: each phase descends a potential by
its Jacobian, and the next phase starts when the potential and its rate have converged.

- arm: φ_arm = |p_WH − target_H|² over the 7 arm joints (damped least squares, joint
  limits). The hand's orientation is a subordinate objective in the null space of the
  position task: it turns toward the orientation the demonstrations held relative to the
  grasp points (``GraspTargets.R_WH``). The arm first goes to a pre-grasp point
  ``approach_offset`` back from the target along the palm normal and above it, then in.
- hand: φ_hand = |p_WT − target_T|² + |p_WI − target_I|² over the wrist (arm joints 4-6)
  and the thumb and index joints.
- close: the fingers go to a fixed closed posture (PD effort limits set the squeeze).
- lift: the hand rises ``lift_height`` straight up, then holds.

The controller integrates a commanded configuration q_d (kinematics are evaluated on q_d,
the plant's PD actuators track it), so the motion is smooth whatever the contacts do;
convergence also asks that the measured arm has caught up with q_d.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from drake_hiergrasp.dataset.demonstration import PALM_CENTER_H
from drake_hiergrasp.robot.r2 import (
    ARM_JOINTS,
    COUPLED_JOINTS,
    HAND_FRAME,
    HAND_JOINTS,
    INDEX_TIP,
    THUMB_TIP,
    actuator_joint_names,
)


class Mode(IntEnum):
    """The controller's phase (its ``mode`` output)."""

    WAIT = 0
    ARM = 1
    HAND = 2
    CLOSE = 3
    LIFT = 4
    DONE = 5
    FAILED = 6


@dataclass
class GraspTargets:
    """Targets of one grasp in the world frame (the grasp-point generator's output)."""

    p_WH: np.ndarray
    p_WT: np.ndarray
    p_WI: np.ndarray
    R_WH: np.ndarray | None = None
    """Preferred hand orientation (3x3), or None (keep the current one)."""
    q_preshape: np.ndarray | None = None
    """The 12 hand joint angles the arm carries to the object (``HAND_JOINTS`` order), or
    None for ``OPEN_HAND``."""
    ok: bool = True
    reason: str = ""
    """Why there are no targets, when ``ok`` is False."""
    source: str = ""
    """Which generator produced them (hier-feat, point-cloud, ...)."""

    @staticmethod
    def none(reason: str, source: str = "") -> GraspTargets:
        z = np.full(3, np.nan)
        return GraspTargets(z, z, z, ok=False, reason=reason, source=source)


FLEXION = np.array([0, 1, 1, 1, 0, 1, 1, 0, 1, 1, 1, 1], float)
"""Which of ``HAND_JOINTS`` curl the fingers (the others spread them or roll the thumb)."""

# The pre-shape the arm carries toward the object: hand open, thumb opposed.
OPEN_HAND = {
    "left_thumb_joint0": -0.3,
    "left_thumb_joint1": 0.2,
    "left_thumb_joint2": 0.1,
    "left_thumb_joint3": 0.0,
    "left_index_joint0": 0.0,
    "left_index_joint1": 0.1,
    "left_index_joint2": 0.1,
    "left_middle_joint0": 0.0,
    "left_middle_joint1": 0.1,
    "left_middle_joint2": 0.1,
    "left_ring_joint0": 0.2,
    "left_little_joint0": 0.2,
}

WRIST_JOINTS = ("left_arm_joint4", "left_arm_joint5", "left_arm_joint6")
HAND_TASK_JOINTS = WRIST_JOINTS + HAND_JOINTS[:7]
"""The joints the hand controller moves: wrist, thumb and index."""


@dataclass
class ControllerConfig:
    """Gains, thresholds and timings of the sequenced controller (SI units)."""

    period: float = 0.01
    """Control period (s)."""
    arm_gain: float = 4.0
    """Task-space gain of the arm phase (1/s)."""
    orientation_gain: float = 2.0
    """Gain of the subordinate orientation objective (1/s); 0 turns it off."""
    orientation_length: float = 0.1
    """Going in (pre-grasp → target), orientation joins position in one task; an angle
    error of 1 rad weighs as much as this many metres."""
    contact_stop_force: float = float("inf")
    """Going in, the arm stops when R2 touches the object this hard (N) (needs the
    ``contact_results`` input). Off by default: measured on the 50 novel-object trials,
    stopping at 1 N (with 4 N for the hand phase) lowered hier-feat's success from 42 %
    to 32 % (fewer objects knocked over, more grasps that never closed on the object)."""
    hand_contact_force: float = float("inf")
    """The hand phase hands over to closing when the contact force exceeds this (N)."""
    hand_gain: float = 4.0
    max_joint_speed: float = 0.8
    """Largest commanded joint speed (rad/s)."""
    damping: float = 0.02
    """Damped-least-squares damping (m)."""
    approach_offset: list[float] = field(default_factory=lambda: [0.08, 0.0])
    """Pre-grasp point: this far back along the approach direction (horizontal, from the
    middle of the thumb and index targets toward the hand target) and this far up (m)."""
    transit_height: float = 0.15
    """The arm first brings the hand this high above the target (m), turned, so that the
    arm does not sweep the object on its way."""
    approach_angle_deg: float = 8.0
    turn_timeout: float = 1.5
    """... or, if the orientation cannot get there (joint limits), after this long (s)."""
    """The pre-grasp is reached when the hand is also within this angle of its
    preferred orientation (so that it turns before it goes in)."""
    waypoint_timeout: float = 2.0
    """A way point (above, pre-grasp) where the arm stalls this long (s) counts as reached."""
    stall_tolerance: float = 0.0
    """The arm also hands over to the hand phase when it has stalled (φ's rate converged)
    for ``waypoint_timeout`` within this distance (m) of its target (a joint limit stops
    it short): the hand phase then reaches the tips with the wrist and fingers. 0: off."""
    arm_tolerance: float = 0.008
    """Arm phase converged: |p_WH − target| below this (m) ..."""
    approach_tolerance: float = 0.015
    """... or, for the pre-grasp point, below this (m) ..."""
    rate_tolerance: float = 0.01
    """... and |dφ/dt|^(1/2) below this (m/s), and the arm tracking q_d within
    ``tracking_tolerance`` (rad)."""
    tracking_tolerance: float = 0.05
    hand_tolerance: float = 0.006
    """Hand phase converged: the rms tip error below this (m), or stalled (rate)."""
    arm_timeout: float = 6.0
    """Arm phase must converge within this (s), else the trial fails."""
    hand_timeout: float = 2.0
    """The hand phase hands over after this (s) even if the tips have not converged
    (contact may stop them)."""
    close_time: float = 1.0
    """Time to close the hand (s)."""
    approach_flexion: float = 1.0
    """During the arm phase the fingers' flexion joints hold this fraction of the
    pre-shape (1: the whole pre-shape; less: a more open hand that the hand phase then
    closes onto the pre-shape, the other fingers over ``shape_time``)."""
    shape_time: float = 0.8
    tucked: dict[str, float] = field(default_factory=dict)
    """Hand joints held at these angles (rad) from the approach until the hand closes,
    whatever the pre-shape: fingers the grasp does not use, curled out of the way."""
    opening: float = 0.03
    """During the arm phase the thumb and index tips are held this far (m) outside their
    targets along the grasp axis."""
    squeeze: float = 0.03
    """Closing: the thumb and index targets move this far toward each other (m)."""
    close_delta: float = 0.5
    """Closing: every flexion joint is commanded this much (rad) beyond where the hand
    phase left it, so fingers in contact squeeze (kp × close_delta of torque) and the
    others curl round the object."""
    lift_height: float = 0.15
    lift_time: float = 1.5
    hold_time: float = 2.0
    workspace: list[float] = field(default_factory=lambda: [0.30, 0.80, -0.15, 0.55, 0.78, 1.20])
    """[x_min, x_max, y_min, y_max, z_min, z_max] (m, world): targets outside this box are
    unreachable for R2's left hand and fail the trial at once."""
    joint_margin: float = 0.02
    """Commands stay this far inside the joint limits (rad)."""


def controller_for(grasp_type: str) -> ControllerConfig:
    """The default controller of a grasp type.

    A cylinder is enveloped: the hand comes in more open (``approach_flexion`` 0.5 of the
    pre-shape, since the demonstrated fingers wrap past the cylinder's far side and would
    sweep it), the thumb and index held ``opening`` 3 cm outside their targets, and the
    hand phase closes it onto the pre-shape. A cuboid is pinched between thumb and index:
    the hand carries its pre-shape with the tips opened 5 cm, and the ring and little
    fingers, which the pinch does not use, are curled out of the way (``tucked``); in the
    demonstrations' mean pre-shape the ring finger is half curled, a hook that caught the
    box's far face on the way in. Both hand over to the hand phase when the arm stalls
    within 3 cm of its target (``stall_tolerance``). Chosen on the 50 novel-object trials
    of ``experiments/grasp_trials.py`` and checked on 30 trials at other random poses
    (``experiments/grasp_trials.py --validation``).
    """
    if grasp_type == "cylinder":
        return ControllerConfig(approach_flexion=0.5, opening=0.03, stall_tolerance=0.03)
    return ControllerConfig(
        opening=0.05,
        stall_tolerance=0.03,
        tucked={"left_ring_joint0": 1.9, "left_little_joint0": 1.9},
    )


class _Kinematics:
    """R2's forward kinematics and Jacobians on a private plant context.

    Works on actuated-joint vectors (arm 7 then hand 12); passive coupled joints follow
    their drivers, and a driver's Jacobian column includes its followers'.
    """

    def __init__(self, plant: MultibodyPlant, model):
        self.plant = plant
        self.ctx = plant.CreateDefaultContext()
        names = list(ARM_JOINTS) + list(HAND_JOINTS)
        joints = [plant.GetJointByName(n, model) for n in names]
        self.names = names
        self.q_index = np.array([j.position_start() for j in joints])
        self.v_index = np.array([j.velocity_start() for j in joints])
        self.lower = np.array([j.position_lower_limits()[0] for j in joints])
        self.upper = np.array([j.position_upper_limits()[0] for j in joints])
        self.followers = []  # (position index, velocity index, driver slot)
        for passive, driver in COUPLED_JOINTS.items():
            j = plant.GetJointByName(passive, model)
            self.followers.append((j.position_start(), j.velocity_start(), names.index(driver)))
        self.frames = {
            "H": plant.GetFrameByName(HAND_FRAME, model),
            "T": plant.GetFrameByName(THUMB_TIP, model),
            "I": plant.GetFrameByName(INDEX_TIP, model),
        }

    def set(self, q_act: np.ndarray) -> None:
        q = self.plant.GetPositions(self.ctx)
        q[self.q_index] = q_act
        for qi, _, slot in self.followers:
            q[qi] = q_act[slot]
        self.plant.SetPositions(self.ctx, q)

    def pose(self, frame: str) -> RigidTransform:
        return self.frames[frame].CalcPoseInWorld(self.ctx)

    def jacobian(self, frame: str, rotational: bool = False) -> np.ndarray:
        """(3, 19) translational (or rotational) Jacobian wrt the actuated joints."""
        plant, W = self.plant, self.plant.world_frame()
        if rotational:
            J = plant.CalcJacobianSpatialVelocity(
                self.ctx, JacobianWrtVariable.kV, self.frames[frame], np.zeros(3), W, W
            )[:3]
        else:
            J = plant.CalcJacobianTranslationalVelocity(
                self.ctx, JacobianWrtVariable.kV, self.frames[frame], np.zeros(3), W, W
            )
        out = J[:, self.v_index].copy()
        for _, vi, slot in self.followers:
            out[:, slot] += J[:, vi]
        return out


def approach_direction(targets: GraspTargets) -> np.ndarray:
    """Horizontal unit vector from the middle of the tip targets toward the palm centre
    (at the hand target, turned as ``R_WH``): the hand comes in against it, palm first, so
    the fingers slide along the object's sides."""
    palm = targets.p_WH
    if targets.R_WH is not None:
        palm = palm + targets.R_WH @ PALM_CENTER_H
    a = palm - (targets.p_WT + targets.p_WI) / 2
    a[2] = 0.0
    n = np.linalg.norm(a)
    return a / n if n > 1e-6 else np.array([-1.0, 0.0, 0.0])


def _dls(J: np.ndarray, e: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares: Jᵀ (J Jᵀ + λ² I)⁻¹ e."""
    return J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(J.shape[0]), e)


def rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Angular velocity (world) that turns R toward R_target: axis * angle."""
    aa = RotationMatrix(R_target @ R.T).ToAngleAxis()
    return aa.axis() * aa.angle()


class SequencedGraspController(LeafSystem):
    """Arm → hand → close → lift, as desired joint positions for R2's PD actuators.

    Input ports:
      - ``targets`` (AbstractValue ``GraspTargets``): read once, when the trial starts
        (perception upstream runs only then), and again when ``replan`` is called.
      - ``plant_state``: the MultibodyPlant's full state.
    Output ports:
      - ``desired_state``: [q_d; 0] for the R2 model instance's actuators (actuator order).
      - ``mode``: the phase, a ``Mode`` value (1-vector).
      - ``phi``: the current phase's potential (1-vector, m²).
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        model,
        config: ControllerConfig | None = None,
        q_initial: np.ndarray | None = None,
        inspector=None,
    ):
        """``inspector`` (the SceneGraph's model inspector) enables the ``contact_results``
        input: the hand then stops going in as soon as it touches the object (a guarded
        move), rather than pushing it."""
        super().__init__()
        self.cfg = config or ControllerConfig()
        unknown = sorted(set(self.cfg.tucked) - set(HAND_JOINTS))
        if unknown:
            raise ValueError(
                f"ControllerConfig.tucked names {unknown}, which are not hand joints; "
                f"choose from {list(HAND_JOINTS)}"
            )
        self.kin = _Kinematics(plant, model)
        self._plant = plant
        self._nq = plant.num_positions()
        act = actuator_joint_names(plant)
        self._act_order = np.array([self.kin.names.index(n) for n in act])
        self._arm = np.arange(7)
        self._task = np.array([self.kin.names.index(n) for n in HAND_TASK_JOINTS])
        self._fingers = np.array([self.kin.names.index(n) for n in HAND_JOINTS[:7]])
        self._open = np.array([OPEN_HAND[n] for n in HAND_JOINTS])
        q0 = np.zeros(19) if q_initial is None else np.asarray(q_initial, float)
        # Discrete state: [q_d (19), mode, t_mode, phi_prev, stage, q_close_start (12)]
        self._n = 19 + 4 + 12
        x0 = np.zeros(self._n)
        x0[:19] = q0
        self._x = self.DeclareDiscreteState(x0)
        self._targets_port = self.DeclareAbstractInputPort(
            "targets", AbstractValue.Make(GraspTargets.none("not connected"))
        )
        self._state_port = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self._latched = self.DeclareAbstractState(
            AbstractValue.Make(GraspTargets.none("not yet perceived"))
        )
        self._status = self.DeclareAbstractState(AbstractValue.Make(""))
        self.DeclareVectorOutputPort("desired_state", BasicVector(2 * len(act)), self._calc_desired)
        self.DeclareVectorOutputPort("mode", BasicVector(1), self._calc_mode)
        self.DeclareVectorOutputPort("phi", BasicVector(1), self._calc_phi)
        self._inspector = inspector
        self._robot_bodies = set(plant.GetBodyIndices(model))
        self._contact_port = None
        if inspector is not None:
            from pydrake.multibody.plant import ContactResults

            self._contact_port = self.DeclareAbstractInputPort(
                "contact_results", AbstractValue.Make(ContactResults())
            )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.cfg.period, 0.0, self._update)

    # -- ports ------------------------------------------------------------------------
    def targets_input_port(self):
        return self._targets_port

    def plant_state_input_port(self):
        return self._state_port

    def _calc_desired(self, context, output):
        q_d = context.get_discrete_state(self._x).value()[:19]
        output.SetFromVector(np.concatenate([q_d[self._act_order], np.zeros(19)]))

    def _calc_mode(self, context, output):
        output.SetFromVector([context.get_discrete_state(self._x).value()[19]])

    def _calc_phi(self, context, output):
        output.SetFromVector([context.get_discrete_state(self._x).value()[21]])

    # -- queries for trial code -------------------------------------------------------
    def mode(self, context) -> Mode:
        return Mode(int(round(context.get_discrete_state(self._x).value()[19])))

    def status(self, context) -> str:
        """Why the controller failed (empty while it has not)."""
        return context.get_abstract_state(self._status).get_value()

    def targets(self, context) -> GraspTargets:
        """The targets latched at the start of the trial."""
        return context.get_abstract_state(self._latched).get_value()

    def replan(self, context) -> None:
        """Perceive again (reads ``targets`` now) and restart from the arm phase."""
        self._latch(context, context.get_mutable_state())

    def unreachable(self, targets: GraspTargets) -> str:
        """Why ``targets`` cannot be reached (empty when they may be)."""
        lo = np.array(self.cfg.workspace[0::2])
        hi = np.array(self.cfg.workspace[1::2])
        for name, p in (("hand", targets.p_WH), ("thumb", targets.p_WT), ("index", targets.p_WI)):
            if not np.all(np.isfinite(p)):
                return f"unreachable target: the {name} target is not a number"
            if np.any(p < lo) or np.any(p > hi):
                return (
                    f"unreachable target: the {name} target {np.round(p, 3).tolist()} m is "
                    f"outside the left hand's workspace {self.cfg.workspace}"
                )
        return ""

    # -- events -----------------------------------------------------------------------
    def contact_force(self, context) -> float:
        """Total contact force (N) between R2 and anything but R2 and the world (table)."""
        if self._contact_port is None or not self._contact_port.HasValue(context):
            return 0.0
        results = self._contact_port.Eval(context)
        plant, robot = self._plant, self._robot_bodies
        world = plant.world_body().index()
        total = 0.0
        pairs = []
        for k in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(k)
            s = info.contact_surface()
            a, b = (
                plant.GetBodyFromFrameId(self._inspector.GetFrameId(i)).index()
                for i in (s.id_M(), s.id_N())
            )
            pairs.append((a, b, np.linalg.norm(info.F_Ac_W().translational())))
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            pairs.append(
                (info.bodyA_index(), info.bodyB_index(), np.linalg.norm(info.contact_force()))
            )
        for a, b, f in pairs:
            if (a in robot) != (b in robot) and world not in (a, b):
                total += f
        return float(total)

    def _measured(self, context) -> np.ndarray:
        x = self._state_port.Eval(context)
        return x[self.kin.q_index]

    def _latch(self, context, state) -> None:
        targets = self._targets_port.Eval(context)
        state.get_mutable_abstract_state(self._latched).set_value(targets)
        x = state.get_mutable_discrete_state(self._x).get_mutable_value()
        x[:19] = self._measured(context)
        x[19:23] = [Mode.ARM, context.get_time(), np.inf, 0]
        status = ""
        if not targets.ok:
            x[19] = Mode.FAILED
            status = targets.reason or "no grasp targets"
        else:
            status = self.unreachable(targets)
            if status:
                x[19] = Mode.FAILED
        state.get_mutable_abstract_state(self._status).set_value(status)

    def _initialize(self, context, state):
        self._latch(context, state)
        return EventStatus.Succeeded()

    def _fail(self, state, x, reason: str) -> None:
        x[19] = Mode.FAILED
        state.get_mutable_abstract_state(self._status).set_value(reason)

    def _enter(self, x, mode: Mode, t: float) -> None:
        x[19], x[20], x[21], x[22] = mode, t, np.inf, 0

    def _step_joints(self, q_d, idx, dq) -> None:
        cfg = self.cfg
        dq = np.clip(dq, -cfg.max_joint_speed, cfg.max_joint_speed)
        q_d[idx] = np.clip(
            q_d[idx] + cfg.period * dq,
            self.kin.lower[idx] + cfg.joint_margin,
            self.kin.upper[idx] - cfg.joint_margin,
        )

    def _arm_goal(self, targets: GraspTargets, stage: int) -> np.ndarray:
        """Stage 0: above the pre-grasp point; 1: the pre-grasp point (back along the palm
        normal and up from the target); 2: the target."""
        if stage == 2:
            return targets.p_WH
        back, up = self.cfg.approach_offset
        goal = targets.p_WH + back * approach_direction(targets) + np.array([0, 0, up])
        if stage == 0:
            goal[2] = max(goal[2], targets.p_WH[2] + self.cfg.transit_height)
        return goal

    def _limited(self, idx, solve):
        """``solve(active)`` → dq with the joints outside ``active`` frozen; joints resting on
        a limit that the step would push further are frozen and the step solved again."""
        cfg = self.cfg
        q_d = self._q_d
        active = np.ones(len(idx), bool)
        for _ in range(3):
            dq = solve(active)
            lo = q_d[idx] <= self.kin.lower[idx] + cfg.joint_margin + 1e-6
            hi = q_d[idx] >= self.kin.upper[idx] - cfg.joint_margin - 1e-6
            blocked = active & ((lo & (dq < 0)) | (hi & (dq > 0)))
            if not blocked.any():
                break
            active &= ~blocked
        return dq * active

    def _arm_step(self, q_d, goal, R_goal, full_pose: bool = False) -> float:
        cfg, kin = self.cfg, self.kin
        kin.set(q_d)
        self._q_d = q_d
        X = kin.pose("H")
        e = goal - X.translation()
        self._angle_error = 0.0
        Jp_full = kin.jacobian("H")[:, self._arm]
        er = None
        if R_goal is not None and cfg.orientation_gain > 0:
            Jr_full = kin.jacobian("H", rotational=True)[:, self._arm]
            er = rotation_error(R_goal, X.rotation().matrix())
            self._angle_error = float(np.degrees(np.linalg.norm(er)))

        def solve(active):
            Jp = Jp_full * active
            if er is not None and full_pose:  # position and orientation as one task
                L = cfg.orientation_length
                J = np.vstack([Jp, L * Jr_full * active])
                return cfg.arm_gain * _dls(J, np.concatenate([e, L * er]), cfg.damping)
            dq = cfg.arm_gain * _dls(Jp, e, cfg.damping)
            if er is not None:
                Jr = Jr_full * active
                N = np.eye(7) - np.linalg.pinv(Jp) @ Jp
                dq += N @ (cfg.orientation_gain * _dls(Jr @ N, er, 0.05))
            return dq

        self._step_joints(q_d, self._arm, self._limited(self._arm, solve))
        return float(e @ e)

    def _preshape(self, targets: GraspTargets) -> np.ndarray:
        return self._open if targets.q_preshape is None else np.asarray(targets.q_preshape)

    def _approach_posture(self, targets: GraspTargets) -> np.ndarray:
        return self._tuck(self.cfg.approach_flexion * self._preshape(targets))

    def _tuck(self, q_hand: np.ndarray) -> np.ndarray:
        """``q_hand`` (``HAND_JOINTS`` order) with the ``tucked`` joints overridden."""
        q_hand = np.array(q_hand, float)
        for name, angle in self.cfg.tucked.items():
            q_hand[HAND_JOINTS.index(name)] = angle
        return q_hand

    def _preshape_step(self, q_d, targets: GraspTargets) -> None:
        """During the arm phase the thumb and index open ``opening`` beyond their targets
        (along the grasp axis), placed relative to the moving hand as they will be
        relative to the hand at its target: the tips clear the object on the way in."""
        if targets.R_WH is None or self.cfg.opening <= 0:
            return
        opened = self._squeezed(targets, -self.cfg.opening)
        X_WHt = RigidTransform(RotationMatrix(targets.R_WH), targets.p_WH)
        self.kin.set(q_d)
        X = self.kin.pose("H") @ X_WHt.inverse()
        moved = GraspTargets(targets.p_WH, X.multiply(opened.p_WT), X.multiply(opened.p_WI))
        self._hand_step(q_d, moved, self._fingers)

    @staticmethod
    def _squeezed(targets: GraspTargets, d: float) -> GraspTargets:
        axis = targets.p_WI - targets.p_WT
        axis /= max(np.linalg.norm(axis), 1e-6)
        return GraspTargets(targets.p_WH, targets.p_WT + d * axis, targets.p_WI - d * axis)

    def _hand_step(self, q_d, targets: GraspTargets, joints=None) -> float:
        cfg, kin = self.cfg, self.kin
        task = self._task if joints is None else joints
        kin.set(q_d)
        eT = targets.p_WT - kin.pose("T").translation()
        eI = targets.p_WI - kin.pose("I").translation()
        J = np.vstack([kin.jacobian("T"), kin.jacobian("I")])[:, task]
        e = np.concatenate([eT, eI])
        self._q_d = q_d
        dq = self._limited(task, lambda active: cfg.hand_gain * _dls(J * active, e, cfg.damping))
        self._step_joints(q_d, task, dq)
        return float(eT @ eT + eI @ eI)

    def _update(self, context, state):
        cfg = self.cfg
        t = context.get_time()
        x = state.get_mutable_discrete_state(self._x).get_mutable_value()
        targets = context.get_abstract_state(self._latched).get_value()
        mode = Mode(int(round(x[19])))
        if mode in (Mode.DONE, Mode.FAILED, Mode.WAIT):
            return EventStatus.Succeeded()
        q_d = x[:19]
        q_before = q_d.copy()
        q = self._measured(context)
        if not np.all(np.isfinite(q)):
            self._fail(state, x, "simulation diverged: the measured joint angles are not finite")
            return EventStatus.Succeeded()
        dt_mode = t - x[20]
        tracking = float(np.max(np.abs(q[self._arm] - q_d[self._arm])))
        if mode == Mode.ARM:
            if x[22] == 0 and dt_mode < cfg.period:  # pre-shape the hand for the approach
                x[7:19] = self._approach_posture(targets)
            stage = int(x[22])
            phi = self._arm_step(
                q_d, self._arm_goal(targets, stage), targets.R_WH, full_pose=stage > 0
            )
            self._preshape_step(q_d, targets)
            rate = abs(x[21] - phi) / cfg.period if np.isfinite(x[21]) else np.inf
            x[21] = phi
            tol = cfg.arm_tolerance if stage == 2 else cfg.approach_tolerance
            if stage == 2 and self.contact_force(context) > cfg.contact_stop_force:
                # Touched the object: stop where the arm is (it lags its command).
                q_d[self._arm] = q[self._arm]
                self._enter(x, Mode.HAND, t)
            elif (
                np.sqrt(rate) < cfg.rate_tolerance
                and tracking < cfg.tracking_tolerance
                and (
                    (
                        np.sqrt(phi) < tol
                        and (
                            stage == 2
                            or self._angle_error < cfg.approach_angle_deg
                            or dt_mode > cfg.turn_timeout
                        )
                    )
                    # A way point the arm cannot quite reach (joint limits): go on from
                    # where it stalled; the target itself must still be reached.
                    or (stage < 2 and dt_mode > cfg.waypoint_timeout)
                    or (dt_mode > cfg.waypoint_timeout and np.sqrt(phi) < cfg.stall_tolerance)
                )
            ):
                if stage < 2:
                    x[20], x[21], x[22] = t, np.inf, stage + 1
                else:
                    self._enter(x, Mode.HAND, t)
            elif dt_mode > cfg.arm_timeout:
                self._fail(
                    state,
                    x,
                    f"controller did not converge: the arm stopped {np.sqrt(phi) * 100:.1f} cm "
                    "from its target (out of reach, or blocked)",
                )
        elif mode == Mode.HAND:
            if cfg.approach_flexion < 1:
                s = min(1.0, dt_mode / cfg.shape_time)
                shaped = self._tuck(self._preshape(targets))
                q_d[14:19] = (1 - s) * self._approach_posture(targets)[7:] + s * shaped[7:]
            phi = self._hand_step(q_d, targets)
            rate = abs(x[21] - phi) / cfg.period if np.isfinite(x[21]) else np.inf
            x[21] = phi
            if (
                (np.sqrt(phi / 2) < cfg.hand_tolerance and np.sqrt(rate) < cfg.rate_tolerance)
                or dt_mode > cfg.hand_timeout
                or self.contact_force(context) > cfg.hand_contact_force
            ):
                self._enter(x, Mode.CLOSE, t)
                x[23:35] = q_d[7:19]
        elif mode == Mode.CLOSE:
            s = min(1.0, dt_mode / cfg.close_time)
            # Thumb and index press toward each other along the grasp axis (their targets
            # pulled together by ``squeeze``: the object stops them, the PD gains set the
            # grip); the other fingers curl by close_delta.
            squeezed = self._squeezed(targets, s * cfg.squeeze)
            self._hand_step(q_d, squeezed, self._fingers)
            others = np.clip(
                x[23:35] + cfg.close_delta * FLEXION, self.kin.lower[7:], self.kin.upper[7:]
            )
            x[14:19] = ((1 - s) * x[23:35] + s * others)[7:]
            if dt_mode >= cfg.close_time + 0.3:
                self._enter(x, Mode.LIFT, t)
                self.kin.set(q_d)
                p = self.kin.pose("H").translation()
                x[22] = 3
                x[23:26] = p + np.array([0, 0, cfg.lift_height])
                x[26:29] = p
        elif mode == Mode.LIFT:
            s = min(1.0, dt_mode / cfg.lift_time)
            goal = x[26:29] + s * (x[23:26] - x[26:29])
            self._arm_step(q_d, goal, targets.R_WH)
            x[21] = float(np.sum((x[23:26] - self.kin.pose("H").translation()) ** 2))
            if dt_mode >= cfg.lift_time + cfg.hold_time:
                self._enter(x, Mode.DONE, t)
        if not np.all(np.isfinite(q_d)):
            x[:19] = q_before
            self._fail(state, x, "controller did not converge: its joint command is not finite")
            return EventStatus.Succeeded()
        x[:19] = q_d
        return EventStatus.Succeeded()
