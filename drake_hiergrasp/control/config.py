"""The sequenced grasp controller's configuration, one dataclass per phase, YAML-loadable.

``ControllerConfig`` holds what every phase shares (period, speed limit, damping, joint
margin, workspace) and one nested config per phase: ``arm`` (arm φ|conv-4 and its way
points), ``preshape`` (the hand the arm carries in, and how the hand phase shapes it),
``hand`` (hand φ|conv-3), ``close`` and ``lift``. The defaults of each grasp type are data,
``models/controllers/<type>.yaml``, loaded on top of these defaults with Drake's typed
YAML loader (as scenarios are, ``drake_hiergrasp.scene.scenario``).
"""

from dataclasses import dataclass, field
from pathlib import Path

from drake_hiergrasp.paths import MODELS_DIR

CONTROLLERS_DIR = MODELS_DIR / "controllers"
"""``<grasp type>.yaml``: each grasp type's controller defaults."""


@dataclass
class ArmConfig:
    """The arm phase: φ_arm = |p_WH − target|² over the 7 arm joints, via way points."""

    gain: float = 4.0
    """Task-space gain (1/s)."""
    orientation_gain: float = 2.0
    """Gain of the subordinate orientation objective (1/s); 0 turns it off."""
    orientation_length: float = 0.1
    """Going in (pre-grasp → target), orientation joins position in one task; an angle
    error of 1 rad weighs as much as this many metres."""
    contact_stop_force: float = float("inf")
    """Going in, the arm stops when R2 touches the object this hard (N) (needs the
    controller's ``contact_results`` input). Off by default: on the novel-object trials
    stopping early lowered hier-feat's success (fewer objects knocked over, more grasps
    that never closed on the object)."""
    approach_offset: list[float] = field(default_factory=lambda: [0.08, 0.0])
    """Pre-grasp point: this far back along the approach direction (horizontal, from the
    middle of the thumb and index targets toward the hand target) and this far up (m)."""
    transit_height: float = 0.15
    """The arm first brings the hand this high above the target (m), turned, so that the
    arm does not sweep the object on its way."""
    clearance: float = 0.015
    """Guarded descent: on the way down to the pre-grasp point, a hand point
    (``clearance_frames``) this close (m) to the perceived object (over its footprint and
    below its top, ``GraspTargets.obstacle``) stops the descent and moves the pre-grasp
    point back; 0 turns the guard off."""
    clearance_frames: list[str] = field(
        default_factory=lambda: ["T", "thumb_distal", "thumb_medial", "I", "index_distal"]
    )
    """The hand points the guard keeps clear (the kinematics' frame names)."""
    retreat_speed: float = 0.1
    """How fast (m/s) a blocked descent moves the pre-grasp point back ..."""
    max_retreat: float = 0.08
    """... up to this much further back (m); after that the hand goes down as it is."""
    approach_angle_deg: float = 8.0
    """The pre-grasp is reached when the hand is also within this angle (deg) of its
    preferred orientation (so that it turns before it goes in) ..."""
    turn_timeout: float = 1.5
    """... or, if the orientation cannot get there (joint limits), after this long (s)."""
    waypoint_timeout: float = 2.0
    """A way point (above, pre-grasp) where the arm stalls this long (s) counts as reached."""
    stall_tolerance: float = 0.0
    """The arm also hands over to the hand phase when it has stalled (φ's rate converged)
    for ``waypoint_timeout`` within this distance (m) of its target (a joint limit stops
    it short): the hand phase then reaches the tips with the wrist and fingers. 0: off."""
    stall_reach: float = 0.0
    """... or, further from its target, when the hand phase, rehearsed on the kinematics
    from where the arm stalled (the arm held, the wrist, thumb and index moving for
    ``hand.timeout``), brings the tips within this rms distance (m) of their targets. 0:
    off."""
    tolerance: float = 0.008
    """Converged: |p_WH − target| below this (m) ..."""
    approach_tolerance: float = 0.015
    """... or, for a way point, below this (m) ..."""
    tracking_tolerance: float = 0.05
    """... and |dφ/dt|^(1/2) below ``ControllerConfig.rate_tolerance`` and the measured
    arm tracking q_d within this (rad)."""
    timeout: float = 6.0
    """The arm phase must converge within this (s), else the trial fails."""


@dataclass
class PreshapeConfig:
    """The hand the arm carries to the object, and how the hand phase shapes it."""

    approach_flexion: float = 1.0
    """During the arm phase the fingers' flexion joints hold this fraction of the
    pre-shape (1: the whole pre-shape; less: a more open hand that the hand phase then
    closes onto the pre-shape, the other fingers over ``shape_time``)."""
    shape_time: float = 0.8
    """Time over which the hand phase closes the other fingers onto the pre-shape (s)."""
    tucked: dict[str, float] = field(default_factory=dict)
    """Hand joints held at these angles (rad) from the approach until the hand closes,
    whatever the pre-shape: fingers the grasp does not use, curled out of the way."""
    opening: float = 0.03
    """During the arm phase the thumb and index tips are held this far (m) outside their
    targets along the grasp axis."""


@dataclass
class HandConfig:
    """The hand phase: φ_hand = |p_WT − target_T|² + |p_WI − target_I|² over the wrist,
    thumb and index joints."""

    gain: float = 4.0
    """Task-space gain (1/s)."""
    tolerance: float = 0.006
    """Converged: the rms tip error below this (m), and φ's rate converged."""
    timeout: float = 2.0
    """The hand phase hands over after this (s) even if the tips have not converged
    (contact may stop them)."""
    contact_force: float = float("inf")
    """The hand phase hands over to closing when the contact force exceeds this (N)."""


@dataclass
class CloseConfig:
    """Closing: thumb and index squeeze along the grasp axis, the other fingers curl."""

    time: float = 1.0
    """Time to close the hand (s)."""
    squeeze: float = 0.03
    """The thumb and index targets move this far toward each other (m)."""
    delta: float = 0.5
    """Every flexion joint is commanded this much (rad) beyond where the hand phase left
    it, so fingers in contact squeeze (kp × delta of torque) and the others curl round
    the object."""


@dataclass
class LiftConfig:
    """Lifting: the hand rises straight up, then holds."""

    height: float = 0.15
    """How far the hand rises (m)."""
    time: float = 1.5
    """Time to rise (s)."""
    hold_time: float = 2.0
    """Time to hold at the top before the controller is done (s)."""


@dataclass
class ControllerConfig:
    """Gains, thresholds and timings of the sequenced controller (SI units), by phase."""

    period: float = 0.01
    """Control period (s)."""
    max_joint_speed: float = 0.8
    """Largest commanded joint speed (rad/s)."""
    damping: float = 0.02
    """Damped-least-squares damping (m)."""
    rate_tolerance: float = 0.01
    """A phase's potential has converged when |dφ/dt|^(1/2) is below this (m/s)."""
    joint_margin: float = 0.02
    """Commands stay this far inside the joint limits (rad)."""
    workspace: list[float] = field(default_factory=lambda: [0.30, 0.80, -0.15, 0.55, 0.78, 1.20])
    """[x_min, x_max, y_min, y_max, z_min, z_max] (m, world): targets outside this box are
    unreachable for R2's left hand and fail the trial at once."""
    arm: ArmConfig = field(default_factory=ArmConfig)
    preshape: PreshapeConfig = field(default_factory=PreshapeConfig)
    hand: HandConfig = field(default_factory=HandConfig)
    close: CloseConfig = field(default_factory=CloseConfig)
    lift: LiftConfig = field(default_factory=LiftConfig)


def load_controller_config(
    filename: str | Path | None = None, text: str | None = None
) -> ControllerConfig:
    """``ControllerConfig``'s defaults, the YAML file on top, then YAML ``text`` on top."""
    from pydrake.common.yaml import yaml_load_typed  # here, so the sequencer needs no Drake

    config = ControllerConfig()
    if filename is not None:
        config = yaml_load_typed(filename=str(filename), defaults=config)
    if text:
        config = yaml_load_typed(data=text, defaults=config)
    return config


def controller_for(grasp_type: str) -> ControllerConfig:
    """The default controller of a grasp type (``models/controllers/<type>.yaml``).

    A cylinder is enveloped: the hand comes in more open (``preshape.approach_flexion``
    below 1, since the demonstrated fingers wrap past the cylinder's far side and would
    sweep it), the thumb and index held ``preshape.opening`` outside their targets, and the
    hand phase closes it onto the pre-shape. A cuboid is pinched between thumb and index:
    the hand carries its pre-shape with the tips opened wider, and the ring and little
    fingers, which the pinch does not use, are curled out of the way (``preshape.tucked``);
    in the demonstrations' mean pre-shape the ring finger is half curled, a hook that
    caught the box's far face on the way in. Both hand over to the hand phase when the arm
    stalls near its target (``arm.stall_tolerance``), or further off where the hand phase,
    rehearsed from there, still reaches the tips (``arm.stall_reach``). Chosen on the
    novel-object trials of ``experiments/grasp_trials.py`` and checked at other random
    poses (``experiments/grasp_trials.py --validation``). Any other type gets the cuboid's.
    """
    path = CONTROLLERS_DIR / f"{grasp_type}.yaml"
    if not path.exists():
        path = CONTROLLERS_DIR / "cuboid.yaml"
    return load_controller_config(path)
