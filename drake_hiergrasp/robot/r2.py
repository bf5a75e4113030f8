"""Our Robonaut-2 model in a MultibodyPlant: names, loading, the neck pose and the hand frames.

The URDF (``models/r2/r2_left_arm_hand.urdf``) is written by ``tools/write_r2_urdf.py`` from
the figures of NASA's public R2 description. This module adds it to a plant, welds the neck
at a configured pose (the paper's camera looks down 55 degrees at the table) and names the
joints and frames the rest of the package uses.

Frames (monogram notation): W world, H hand frame (R2's ``left_palm``), T thumb tip,
I index tip, C the head camera's optical frame (``asus_rgb_optical_frame``).
"""

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex, ModelInstanceIndex

from drake_hiergrasp.errors import SceneError
from drake_hiergrasp.paths import MODELS_DIR
from drake_hiergrasp.robot.joints import (  # noqa: F401 (re-exported: callers import them here)
    ARM_JOINTS,
    CAMERA_FRAME,
    COUPLED_JOINTS,
    FINGERTIPS,
    HAND_FRAME,
    HAND_JOINTS,
    INDEX_TIP,
    PALM_CENTER_H,
    THUMB_TIP,
    WRIST_FRAME,
)

R2_URDF = MODELS_DIR / "r2" / "r2_left_arm_hand.urdf"

NECK_JOINTS: tuple[str, ...] = ("r2_neck_joint0", "r2_neck_joint1", "r2_neck_joint2")

HAND_CONTACTS: tuple[str, ...] = ("hydroelastic", "pinch", "point")
"""How the hand touches (``R2Config.hand_contact``)."""

PINCH_LINKS: tuple[str, ...] = (
    "left_thumb_medial",
    "left_thumb_distal",
    "left_index_medial",
    "left_index_distal",
)
"""The links that stay hydroelastic with ``hand_contact='pinch'``: the thumb's and the
index's last two phalanges, which carry the grasp."""

_HYDROELASTIC_TAGS = ("compliant_hydroelastic", "hydroelastic_modulus", "mesh_resolution_hint")


ARM_READY_POSE = np.array([0.87, -1.4, -1.83, -2.44, 1.4, 0.0, 0.0])
"""R2's "Left Arm Ready Pose" (its SRDF), radians."""


@dataclass
class R2Config:
    """How R2 is set up in a scene."""

    neck_deg: list[float] = field(default_factory=lambda: [-32.0, 16.5, -20.9])
    """Neck joints 0 (lower pitch), 1 (yaw), 2 (upper pitch) [deg], welded at this pose.
    The default tilts the head camera 55 deg down, as in the paper, and turns it 27 deg
    toward the left hand's working area on the table."""

    arm_initial: list[float] = field(default_factory=lambda: ARM_READY_POSE.tolist())
    """Initial left-arm joint angles [rad] (default: R2's ready pose)."""

    hand_initial: list[float] = field(default_factory=lambda: [0.0] * 12)
    """Initial angles of the 12 actuated hand joints [rad], in ``HAND_JOINTS`` order."""

    hand_contact: str = "hydroelastic"
    """'hydroelastic': the fingers and palm are compliant hydroelastic (1e6 Pa), the
    model's own. 'pinch': only ``PINCH_LINKS`` (the thumb's and the index's last two
    phalanges) stay hydroelastic, the other links touch by point contact (their 3e4 N/m
    stiffness, the same friction). 'point': the whole hand by point contact. Where a trial's
    time goes (``benchmarks/bench_trial.py``): compliant hand links against a compliant
    object. On the 100 development trials (pose seed 3131, ``experiments/grasp_trials.py
    --development``) 'pinch' changed no outcome and 'point' 4 of the point-cloud baseline's
    marginal grasps."""


@dataclass
class R2Handles:
    """What the rest of the package needs to find in a plant holding R2."""

    model: ModelInstanceIndex
    arm_joints: list
    hand_joints: list

    def arm_position_indices(self) -> list[int]:
        return [j.position_start() for j in self.arm_joints]

    def hand_position_indices(self) -> list[int]:
        return [j.position_start() for j in self.hand_joints]


def add_r2(plant: MultibodyPlant, config: R2Config | None = None) -> R2Handles:
    """Adds R2 to ``plant`` (before ``Finalize``) and welds its neck at ``config.neck_deg``.

    The stand is welded to the world at the origin, facing +x. Raises ``ValueError`` for a
    neck pose outside the joint limits.
    """
    config = config or R2Config()
    if len(config.neck_deg) != 3:
        raise SceneError(f"r2.neck_deg must have 3 angles in degrees, got {config.neck_deg}")
    text = r2_urdf_text(config.neck_deg, config.hand_contact)
    (model,) = Parser(plant).AddModelsFromString(text, "urdf")
    return R2Handles(
        model=model,
        arm_joints=[plant.GetJointByName(n, model) for n in ARM_JOINTS],
        hand_joints=[plant.GetJointByName(n, model) for n in HAND_JOINTS],
    )


def r2_urdf_text(neck_deg, hand_contact: str = "hydroelastic") -> str:
    """The URDF with its neck joints turned into fixed joints at ``neck_deg`` and the hand's
    hydroelastic properties removed as ``hand_contact`` says (``R2Config.hand_contact``).

    (Drake cannot remove joints from a plant with coupler constraints, so the weld is made
    in the file: a revolute joint at angle q is a fixed joint with origin X_PJ * Rz(q).)
    """
    if hand_contact not in HAND_CONTACTS:
        raise SceneError(f"r2.hand_contact is {hand_contact!r}; use one of {HAND_CONTACTS}")
    # Keep the "drake:" prefix: Drake's parser matches extension tags by that exact name.
    ET.register_namespace("drake", "http://drake.mit.edu")
    root = ET.fromstring(R2_URDF.read_text())
    if hand_contact != "hydroelastic":
        kept = PINCH_LINKS if hand_contact == "pinch" else ()
        for link in root.iter("link"):
            if link.get("name") in kept:
                continue
            for props in link.iter("{http://drake.mit.edu}proximity_properties"):
                for tag in _HYDROELASTIC_TAGS:
                    for el in props.findall(f"{{http://drake.mit.edu}}{tag}"):
                        props.remove(el)
    for name, deg in zip(NECK_JOINTS, neck_deg):
        joint = root.find(f"joint[@name='{name}']")
        limit = joint.find("limit")
        lo, hi = float(limit.get("lower")), float(limit.get("upper"))
        q = np.radians(deg)
        if not lo - 1e-9 <= q <= hi + 1e-9:
            raise SceneError(
                f"r2.neck_deg: {name} = {deg} deg is outside its limits "
                f"[{np.degrees(lo):.1f}, {np.degrees(hi):.1f}] deg"
            )
        origin = joint.find("origin")
        xyz = [float(v) for v in origin.get("xyz").split()]
        rpy = [float(v) for v in origin.get("rpy").split()]
        R = RotationMatrix(RollPitchYaw(rpy)) @ RotationMatrix.MakeZRotation(q)
        origin.set("rpy", " ".join(f"{v:.12g}" for v in RollPitchYaw(R).vector()))
        origin.set("xyz", " ".join(f"{v:.12g}" for v in xyz))
        joint.set("type", "fixed")
        for tag in ("axis", "limit", "dynamics"):
            for el in joint.findall(tag):
                joint.remove(el)
    return ET.tostring(root, encoding="unicode")


def set_default_r2_positions(plant: MultibodyPlant, r2: R2Handles, config: R2Config) -> None:
    """Sets the plant's default arm and hand angles from ``config``."""
    if len(config.arm_initial) != 7 or len(config.hand_initial) != 12:
        raise SceneError("r2.arm_initial needs 7 angles and r2.hand_initial 12 (radians)")
    for joint, q in zip(
        r2.arm_joints + r2.hand_joints, list(config.arm_initial) + list(config.hand_initial)
    ):
        joint.set_default_angle(q)
    for passive, driver in COUPLED_JOINTS.items():
        plant.GetJointByName(passive, r2.model).set_default_angle(
            plant.GetJointByName(driver, r2.model).get_default_angle()
        )


def actuator_joint_names(plant: MultibodyPlant) -> list[str]:
    """Joint name of each actuator, in actuator index order (the plant's u ordering)."""
    return [
        plant.get_joint_actuator(JointActuatorIndex(i)).joint().name()
        for i in range(plant.num_actuators())
    ]
