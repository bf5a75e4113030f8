"""The grasp sequencer: arm φ|conv-4 → hand φ|conv-3 → close → lift, in plain Python.

Paper Section IV-C, in the spirit of the control basis: each phase descends a potential by
its Jacobian, and the next phase starts when the potential and its rate have converged.

- arm: φ_arm = |p_WH − target_H|² over the 7 arm joints (damped least squares, joint
  limits). The hand's orientation is a subordinate objective in the null space of the
  position task: it turns toward the orientation the demonstrations held relative to the
  grasp points (``GraspTargets.R_WH``). The arm first goes above a pre-grasp point, then to
  the pre-grasp point ``arm.approach_offset`` back from the target along the approach
  direction, then in. The way down to the pre-grasp point is guarded: where the targets
  carry the perceived object (``GraspTargets.obstacle``), a hand point that comes within
  ``arm.clearance`` of it (over its footprint, below its top) stops the descent and moves
  the pre-grasp point further back until the hand is clear (``arm.max_retreat``).
- hand: φ_hand = |p_WT − target_T|² + |p_WI − target_I|² over the wrist (arm joints 4-6)
  and the thumb and index joints.
- close: thumb and index squeeze along the grasp axis, the other fingers curl.
- lift: the hand rises ``lift.height`` straight up, then holds.

The sequencer integrates a commanded configuration q_d (kinematics are evaluated on q_d,
the plant's PD actuators track it), so the motion is smooth whatever the contacts do;
convergence also asks that the measured arm has caught up with q_d.

No Drake here: the robot's kinematics come in as an object with the ``Kinematics``
methods (``drake_hiergrasp.robot.kinematics.R2Kinematics`` on a plant, or a stand-in in
tests), and everything the sequencer remembers is one ``SequencerState``.
``drake_hiergrasp.control.grasp_controller.SequencedGraspController`` is the LeafSystem
that holds that state and calls ``GraspSequencer.step`` every period.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Protocol

import numpy as np

from drake_hiergrasp.control.config import ControllerConfig
from drake_hiergrasp.geometry import convex_hull
from drake_hiergrasp.robot.joints import ARM_JOINTS, HAND_JOINTS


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
class Obstacle:
    """The perceived object as the hand must clear it on the way down: a vertical prism,
    its footprint a convex polygon in the world's xy plane, up to ``top``."""

    footprint: np.ndarray
    """(M, 2) the polygon's corners (world x, y; m), counter-clockwise."""
    top: float
    """World z of its top (m)."""

    @staticmethod
    def around(points_W: np.ndarray, top_quantile: float = 0.98) -> Obstacle | None:
        """The prism around ``points_W`` (N, 3): their xy points' convex hull, up to the
        ``top_quantile`` of their heights (a few flying pixels do not raise it); None for
        fewer than 3 points or a degenerate footprint."""
        pts = np.asarray(points_W, float)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) < 3:
            return None
        hull = convex_hull(pts[:, :2])
        if len(hull) < 3:
            return None
        return Obstacle(hull, float(np.quantile(pts[:, 2], top_quantile)))

    def clearance(self, p_W: np.ndarray) -> float:
        """How far (m) ``p_W`` is clear of the prism: above its top, or outside its
        footprint (the larger; the distance to the nearest edge's line outside, a lower
        bound of the true distance past a corner); negative inside."""
        a = self.footprint
        b = np.roll(a, -1, axis=0)
        e = b - a
        n = np.stack([e[:, 1], -e[:, 0]], 1) / np.linalg.norm(e, axis=1, keepdims=True)
        outside = float(np.max(((p_W[:2] - a) * n).sum(1)))
        return max(outside, float(p_W[2] - self.top))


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
    obstacle: Obstacle | None = None
    """The perceived object, for the guarded descent to the pre-grasp point (None: not
    guarded)."""

    @staticmethod
    def none(reason: str, source: str = "") -> GraspTargets:
        """No targets, and why."""
        z = np.full(3, np.nan)
        return GraspTargets(z, z, z, ok=False, reason=reason, source=source)


FLEXION = np.array([0, 1, 1, 1, 0, 1, 1, 0, 1, 1, 1, 1], float)
"""Which of ``HAND_JOINTS`` curl the fingers (the others spread them or roll the thumb)."""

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
"""The pre-shape the arm carries toward the object when the targets bring none: hand open,
thumb opposed."""

WRIST_JOINTS = ("left_arm_joint4", "left_arm_joint5", "left_arm_joint6")
HAND_TASK_JOINTS = WRIST_JOINTS + HAND_JOINTS[:7]
"""The joints the hand phase moves: wrist, thumb and index."""

JOINTS = ARM_JOINTS + HAND_JOINTS
"""The sequencer's joint vector q_d: the 7 arm joints, then the 12 hand joints."""

CLOSE_SETTLE = 0.3
"""After closing, the hand holds this long (s) before the lift starts."""

REHEARSAL_PERIOD = 0.25
"""A stalled arm rehearses the hand phase (``GraspSequencer.hand_reach``) at most this
often (s, simulated)."""

LIFT_STAGE = 3
"""``SequencerState.stage`` while lifting (0-2 are the arm phase's way points)."""


class Kinematics(Protocol):
    """What the sequencer needs of a robot, on the 19-joint vector ``JOINTS``: frames
    "H" (hand), "T" (thumb tip) and "I" (index tip), evaluated at the joints last ``set``."""

    lower: np.ndarray
    """Lower joint limits (rad, ``JOINTS`` order)."""
    upper: np.ndarray
    """Upper joint limits (rad)."""
    frames: Collection[str]
    """The frames it can evaluate: "H", "T" and "I", and any of ``ArmConfig.
    clearance_frames`` (the guarded descent checks only the ones it has)."""

    def set(self, q: np.ndarray) -> None:
        """Sets the joints."""

    def pose(self, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """(R_WF, p_WF)."""

    def position(self, frame: str) -> np.ndarray:
        """p_WF."""

    def jacobian(self, frame: str, rotational: bool = False) -> np.ndarray:
        """(3, 19) translational (or rotational) Jacobian."""

    def carry(
        self, R_WG: np.ndarray, p_WG: np.ndarray, points_W: Sequence[np.ndarray]
    ) -> list[np.ndarray]:
        """Points placed relative to the current hand as they are relative to (R_WG, p_WG)."""

    def rotation_error(self, R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Angular velocity (world) that turns R toward R_target: axis * angle."""


@dataclass
class SequencerState:
    """Everything the sequencer remembers between steps."""

    q_d: np.ndarray
    """The commanded joints (``JOINTS`` order, rad)."""
    mode: Mode = Mode.WAIT
    t_mode: float = 0.0
    """When the current mode (or arm way point) began (s)."""
    phi: float = 0.0
    """The current phase's potential at the last step (m²); inf right after a change."""
    stage: int = 0
    """Arm phase: the way point, 0 above the pre-grasp point, 1 the pre-grasp point, 2 the
    target; ``LIFT_STAGE`` while lifting; 0 otherwise."""
    q_close: np.ndarray = field(default_factory=lambda: np.zeros(len(HAND_JOINTS)))
    """The hand joints where the hand phase left them (closing starts there)."""
    lift_start: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """p_WH when the lift began."""
    lift_goal: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """p_WH at the top of the lift."""
    targets: GraspTargets = field(default_factory=lambda: GraspTargets.none("not yet perceived"))
    """The targets latched at the start; read-only from then on (copies of the state share
    them)."""
    status: str = ""
    """Why the sequencer failed (empty while it has not)."""
    retreat: float = 0.0
    """How much further back (m) than ``arm.approach_offset`` the guarded descent has
    moved the pre-grasp point."""
    t_rehearsed: float = -np.inf
    """When the arm phase last rehearsed the hand phase from a stalled arm (s)."""

    def __deepcopy__(self, memo) -> SequencerState:
        # Drake clones abstract state with deepcopy at every update: copy the arrays
        # directly rather than through deepcopy's generic path.
        return SequencerState(
            self.q_d.copy(),
            self.mode,
            self.t_mode,
            self.phi,
            self.stage,
            self.q_close.copy(),
            self.lift_start.copy(),
            self.lift_goal.copy(),
            self.targets,  # read-only once latched: shared, not copied
            self.status,
            self.retreat,
            self.t_rehearsed,
        )


def approach_direction(targets: GraspTargets, p_HP: np.ndarray) -> np.ndarray:
    """Horizontal unit vector from the middle of the tip targets toward the palm centre P
    (``p_HP`` in the hand frame, at the hand target, turned as ``R_WH``): the hand comes in
    against it, palm first, so the fingers slide along the object's sides."""
    palm = targets.p_WH
    if targets.R_WH is not None:
        palm = palm + targets.R_WH @ p_HP
    a = palm - (targets.p_WT + targets.p_WI) / 2
    a[2] = 0.0
    n = np.linalg.norm(a)
    return a / n if n > 1e-6 else np.array([-1.0, 0.0, 0.0])


def _dls(J: np.ndarray, e: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares: Jᵀ (J Jᵀ + λ² I)⁻¹ e."""
    return J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(J.shape[0]), e)


def squeezed(targets: GraspTargets, d: float) -> GraspTargets:
    """The thumb and index targets moved ``d`` (m) toward each other along the grasp axis
    (apart for d < 0)."""
    axis = targets.p_WI - targets.p_WT
    axis /= max(np.linalg.norm(axis), 1e-6)
    return GraspTargets(targets.p_WH, targets.p_WT + d * axis, targets.p_WI - d * axis)


class GraspSequencer:
    """The phases of a grasp as methods on a ``SequencerState``: ``start`` latches the
    targets, ``step`` advances one control period (``arm``, ``hand``, ``close``, ``lift``).

    ``kinematics`` evaluates the robot (see ``Kinematics``); ``p_HP`` is the palm centre in
    the hand frame (the approach direction points at it).
    """

    def __init__(
        self,
        config: ControllerConfig,
        kinematics: Kinematics,
        p_HP: np.ndarray,
    ):
        self.cfg = config
        unknown = sorted(set(config.preshape.tucked) - set(HAND_JOINTS))
        if unknown:
            raise ValueError(
                f"ControllerConfig.preshape.tucked names {unknown}, which are not hand "
                f"joints; choose from {list(HAND_JOINTS)}"
            )
        self.kin = kinematics
        self.p_HP = np.asarray(p_HP, float)
        self._arm = np.arange(7)
        self._task = np.array([JOINTS.index(n) for n in HAND_TASK_JOINTS])
        self._fingers = np.array([JOINTS.index(n) for n in HAND_JOINTS[:7]])
        self._open = np.array([OPEN_HAND[n] for n in HAND_JOINTS])

    def initial_state(self, q_initial: np.ndarray | None = None) -> SequencerState:
        """Waiting for targets, commanding ``q_initial`` (zeros if None)."""
        q0 = np.zeros(len(JOINTS)) if q_initial is None else np.asarray(q_initial, float)
        return SequencerState(q_d=np.array(q0, float))

    # -- starting ---------------------------------------------------------------------
    def start(self, s: SequencerState, targets: GraspTargets, t: float, q: np.ndarray) -> None:
        """Latches ``targets`` at time ``t`` with the measured joints ``q``: the arm phase
        starts from where the robot is, or the sequencer fails at once if the targets are
        missing or out of reach."""
        s.targets = targets
        s.q_d = np.array(q, float)
        s.mode, s.t_mode, s.phi, s.stage = Mode.ARM, t, np.inf, 0
        s.retreat = 0.0
        status = ""
        if not targets.ok:
            s.mode = Mode.FAILED
            status = targets.reason or "no grasp targets"
        else:
            status = self.unreachable(targets)
            if status:
                s.mode = Mode.FAILED
        s.status = status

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

    # -- one period -------------------------------------------------------------------
    def step(
        self,
        s: SequencerState,
        t: float,
        q: np.ndarray,
        contact_force: Callable[[], float] = lambda: 0.0,
    ) -> None:
        """Advances ``s`` one control period at time ``t``, given the measured joints ``q``
        and ``contact_force()``, the total force (N) between the robot and the objects
        (asked only when a phase's hand-over depends on it)."""
        if s.mode in (Mode.DONE, Mode.FAILED, Mode.WAIT):
            return
        q_before = s.q_d.copy()
        if not np.all(np.isfinite(q)):
            self._fail(s, "simulation diverged: the measured joint angles are not finite")
            return
        dt_mode = t - s.t_mode
        if s.mode == Mode.ARM:
            self.arm(s, t, q, dt_mode, contact_force)
        elif s.mode == Mode.HAND:
            self.hand(s, t, dt_mode, contact_force)
        elif s.mode == Mode.CLOSE:
            self.close(s, t, dt_mode)
        elif s.mode == Mode.LIFT:
            self.lift(s, t, dt_mode)
        if not np.all(np.isfinite(s.q_d)):
            s.q_d[:] = q_before
            self._fail(s, "controller did not converge: its joint command is not finite")

    def arm(
        self,
        s: SequencerState,
        t: float,
        q: np.ndarray,
        dt_mode: float,
        contact_force: Callable[[], float],
    ) -> None:
        """Arm phase: to the way point ``s.stage``, then the next; at the target, hand over
        to the hand phase (or fail after ``arm.timeout``)."""
        cfg, arm = self.cfg, self.cfg.arm
        q_d, targets = s.q_d, s.targets
        tracking = float(np.max(np.abs(q[self._arm] - q_d[self._arm])))
        if s.stage == 0 and dt_mode < cfg.period:  # pre-shape the hand for the approach
            q_d[7:19] = self.approach_posture(targets)
        stage = int(s.stage)
        goal = self.arm_goal(targets, stage, s.retreat)
        if stage == 1 and s.retreat < arm.max_retreat and self._blocked(q_d, targets):
            # A hand point is over the object and about to touch it: do not go lower;
            # move the pre-grasp point back (the hand follows it) until the hand is clear.
            s.retreat = min(s.retreat + arm.retreat_speed * cfg.period, arm.max_retreat)
            goal = self.arm_goal(targets, stage, s.retreat)
            goal[2] = max(goal[2], self.kin.position("H")[2])
        phi, angle_error = self._arm_step(q_d, goal, targets.R_WH, full_pose=stage > 0)
        self._preshape_step(q_d, targets)
        rate = abs(s.phi - phi) / cfg.period if np.isfinite(s.phi) else np.inf
        s.phi = phi
        tol = arm.tolerance if stage == 2 else arm.approach_tolerance
        if stage == 2 and contact_force() > arm.contact_stop_force:
            # Touched the object: stop where the arm is (it lags its command).
            q_d[self._arm] = q[self._arm]
            self._enter(s, Mode.HAND, t)
        elif (
            np.sqrt(rate) < cfg.rate_tolerance
            and tracking < arm.tracking_tolerance
            and (
                (
                    np.sqrt(phi) < tol
                    and (
                        stage == 2
                        or angle_error < arm.approach_angle_deg
                        or dt_mode > arm.turn_timeout
                    )
                )
                # A way point the arm cannot quite reach (joint limits): go on from where
                # it stalled; the target itself must still be reached.
                or (stage < 2 and dt_mode > arm.waypoint_timeout)
                or (
                    dt_mode > arm.waypoint_timeout
                    and (
                        np.sqrt(phi) < arm.stall_tolerance
                        or (stage == 2 and self._hand_reaches(s, t))
                    )
                )
            )
        ):
            if stage < 2:
                s.t_mode, s.phi, s.stage = t, np.inf, stage + 1
            else:
                self._enter(s, Mode.HAND, t)
        elif dt_mode > arm.timeout:
            self._fail(
                s,
                f"controller did not converge: the arm stopped {np.sqrt(phi) * 100:.1f} cm "
                "from its target (out of reach, or blocked)",
            )

    def hand(
        self, s: SequencerState, t: float, dt_mode: float, contact_force: Callable[[], float]
    ) -> None:
        """Hand phase: the thumb and index tips to their targets; hand over to closing when
        they converge, after ``hand.timeout``, or on contact."""
        cfg, hand = self.cfg, self.cfg.hand
        q_d, targets = s.q_d, s.targets
        if cfg.preshape.approach_flexion < 1:
            r = min(1.0, dt_mode / cfg.preshape.shape_time)
            shaped = self.tuck(self.preshape(targets))
            q_d[14:19] = (1 - r) * self.approach_posture(targets)[7:] + r * shaped[7:]
        phi = self._hand_step(q_d, targets)
        rate = abs(s.phi - phi) / cfg.period if np.isfinite(s.phi) else np.inf
        s.phi = phi
        if (
            (np.sqrt(phi / 2) < hand.tolerance and np.sqrt(rate) < cfg.rate_tolerance)
            or dt_mode > hand.timeout
            or contact_force() > hand.contact_force
        ):
            self._enter(s, Mode.CLOSE, t)
            s.q_close = q_d[7:19].copy()

    def close(self, s: SequencerState, t: float, dt_mode: float) -> None:
        """Closing: thumb and index press toward each other along the grasp axis (their
        targets pulled together by ``close.squeeze``: the object stops them, the PD gains
        set the grip); the other fingers curl by ``close.delta``. Then the lift."""
        close = self.cfg.close
        q_d, kin = s.q_d, self.kin
        r = min(1.0, dt_mode / close.time)
        self._hand_step(q_d, squeezed(s.targets, r * close.squeeze), self._fingers)
        others = np.clip(s.q_close + close.delta * FLEXION, kin.lower[7:], kin.upper[7:])
        q_d[14:19] = ((1 - r) * s.q_close + r * others)[7:]
        if dt_mode >= close.time + CLOSE_SETTLE:
            self._enter(s, Mode.LIFT, t)
            kin.set(q_d)
            p = kin.position("H")
            s.stage = LIFT_STAGE
            s.lift_goal = p + np.array([0, 0, self.cfg.lift.height])
            s.lift_start = np.array(p, float)

    def lift(self, s: SequencerState, t: float, dt_mode: float) -> None:
        """Lifting: the hand rises to ``s.lift_goal`` over ``lift.time``, holds, then done."""
        lift = self.cfg.lift
        r = min(1.0, dt_mode / lift.time)
        goal = s.lift_start + r * (s.lift_goal - s.lift_start)
        self._arm_step(s.q_d, goal, s.targets.R_WH)
        s.phi = float(np.sum((s.lift_goal - self.kin.position("H")) ** 2))
        if dt_mode >= lift.time + lift.hold_time:
            self._enter(s, Mode.DONE, t)

    # -- postures ---------------------------------------------------------------------
    def preshape(self, targets: GraspTargets) -> np.ndarray:
        """The targets' hand pre-shape (``HAND_JOINTS`` order), or ``OPEN_HAND``."""
        return self._open if targets.q_preshape is None else np.asarray(targets.q_preshape)

    def approach_posture(self, targets: GraspTargets) -> np.ndarray:
        """The hand the arm carries in: the pre-shape's ``approach_flexion``, tucked."""
        return self.tuck(self.cfg.preshape.approach_flexion * self.preshape(targets))

    def tuck(self, q_hand: np.ndarray) -> np.ndarray:
        """``q_hand`` (``HAND_JOINTS`` order) with the ``preshape.tucked`` joints overridden."""
        q_hand = np.array(q_hand, float)
        for name, angle in self.cfg.preshape.tucked.items():
            q_hand[HAND_JOINTS.index(name)] = angle
        return q_hand

    def arm_goal(self, targets: GraspTargets, stage: int, retreat: float = 0.0) -> np.ndarray:
        """Stage 0: above the pre-grasp point; 1: the pre-grasp point (back along the
        approach direction and up from the target, ``retreat`` further back); 2: the
        target."""
        if stage == 2:
            return targets.p_WH
        back, up = self.cfg.arm.approach_offset
        back += retreat
        goal = targets.p_WH + back * approach_direction(targets, self.p_HP) + np.array([0, 0, up])
        if stage == 0:
            goal[2] = max(goal[2], targets.p_WH[2] + self.cfg.arm.transit_height)
        return goal

    def hand_reach(self, q_d: np.ndarray, targets: GraspTargets) -> float:
        """The tips' rms distance (m) from their targets that the hand phase would leave
        from ``q_d`` with the arm held: its steps rehearsed on the kinematics alone for
        ``hand.timeout`` (or until they converge)."""
        cfg = self.cfg
        q = np.array(q_d, float)
        rms = np.inf
        for _ in range(max(1, int(round(cfg.hand.timeout / cfg.period)))):
            rms_before, rms = rms, np.sqrt(self._hand_step(q, targets) / 2)
            if rms < cfg.hand.tolerance or abs(rms_before - rms) < 1e-5:
                break
        return float(rms)

    def _hand_reaches(self, s: SequencerState, t: float) -> bool:
        """Whether the hand phase can still place the tips from where the arm stalled
        (``arm.stall_reach``, ``hand_reach``); rehearsed at most every
        ``REHEARSAL_PERIOD``."""
        reach = self.cfg.arm.stall_reach
        if reach <= 0 or t - s.t_rehearsed < REHEARSAL_PERIOD:
            return False
        s.t_rehearsed = t
        return self.hand_reach(s.q_d, s.targets) < reach

    def _blocked(self, q_d: np.ndarray, targets: GraspTargets) -> bool:
        """Whether, at ``q_d``, a hand point (``arm.clearance_frames``, those the
        kinematics has) is within ``arm.clearance`` of ``targets.obstacle``; False when
        the targets carry none or the guard is off."""
        arm = self.cfg.arm
        if targets.obstacle is None or arm.clearance <= 0:
            return False
        self.kin.set(q_d)
        return any(
            targets.obstacle.clearance(self.kin.position(f)) < arm.clearance
            for f in arm.clearance_frames
            if f in self.kin.frames
        )

    # -- mode changes -----------------------------------------------------------------
    @staticmethod
    def _fail(s: SequencerState, reason: str) -> None:
        s.mode = Mode.FAILED
        s.status = reason

    @staticmethod
    def _enter(s: SequencerState, mode: Mode, t: float) -> None:
        s.mode, s.t_mode, s.phi, s.stage = mode, t, np.inf, 0

    # -- descent steps ----------------------------------------------------------------
    def _step_joints(self, q_d, idx, dq) -> None:
        cfg = self.cfg
        dq = np.clip(dq, -cfg.max_joint_speed, cfg.max_joint_speed)
        q_d[idx] = np.clip(
            q_d[idx] + cfg.period * dq,
            self.kin.lower[idx] + cfg.joint_margin,
            self.kin.upper[idx] - cfg.joint_margin,
        )

    def _limited(self, q_d, idx, solve):
        """``solve(active)`` → dq with the joints outside ``active`` frozen; joints resting on
        a limit that the step would push further are frozen and the step solved again."""
        cfg = self.cfg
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

    def _arm_step(self, q_d, goal, R_goal, full_pose: bool = False) -> tuple[float, float]:
        """One arm descent step; returns φ_arm and the hand's angle error (deg)."""
        cfg, arm, kin = self.cfg, self.cfg.arm, self.kin
        kin.set(q_d)
        R, p = kin.pose("H")
        e = goal - p
        angle_error = 0.0
        Jp_full = kin.jacobian("H")[:, self._arm]
        er = None
        if R_goal is not None and arm.orientation_gain > 0:
            Jr_full = kin.jacobian("H", rotational=True)[:, self._arm]
            er = kin.rotation_error(R_goal, R)
            angle_error = float(np.degrees(np.linalg.norm(er)))

        def solve(active):
            Jp = Jp_full * active
            if er is not None and full_pose:  # position and orientation as one task
                L = arm.orientation_length
                J = np.vstack([Jp, L * Jr_full * active])
                return arm.gain * _dls(J, np.concatenate([e, L * er]), cfg.damping)
            dq = arm.gain * _dls(Jp, e, cfg.damping)
            if er is not None:
                Jr = Jr_full * active
                N = np.eye(7) - np.linalg.pinv(Jp) @ Jp
                dq += N @ (arm.orientation_gain * _dls(Jr @ N, er, 0.05))
            return dq

        self._step_joints(q_d, self._arm, self._limited(q_d, self._arm, solve))
        return float(e @ e), angle_error

    def _preshape_step(self, q_d, targets: GraspTargets) -> None:
        """During the arm phase the thumb and index open ``preshape.opening`` beyond their
        targets (along the grasp axis), placed relative to the moving hand as they will be
        relative to the hand at its target: the tips clear the object on the way in."""
        opening = self.cfg.preshape.opening
        if targets.R_WH is None or opening <= 0:
            return
        opened = squeezed(targets, -opening)
        self.kin.set(q_d)
        p_WT, p_WI = self.kin.carry(targets.R_WH, targets.p_WH, (opened.p_WT, opened.p_WI))
        self._hand_step(q_d, GraspTargets(targets.p_WH, p_WT, p_WI), self._fingers)

    def _hand_step(self, q_d, targets: GraspTargets, joints=None) -> float:
        cfg, kin = self.cfg, self.kin
        task = self._task if joints is None else joints
        kin.set(q_d)
        eT = targets.p_WT - kin.position("T")
        eI = targets.p_WI - kin.position("I")
        J = np.vstack([kin.jacobian("T"), kin.jacobian("I")])[:, task]
        e = np.concatenate([eT, eI])
        dq = self._limited(
            q_d, task, lambda active: cfg.hand.gain * _dls(J * active, e, cfg.damping)
        )
        self._step_joints(q_d, task, dq)
        return float(eT @ eT + eI @ eI)
