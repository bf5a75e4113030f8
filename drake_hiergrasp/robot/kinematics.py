"""R2's hand kinematics on a plant: the hand frame H and the thumb (T) and index (I) tips.

``R2Kinematics`` is what the grasp sequencer (``drake_hiergrasp.control.sequencer``) asks
of a robot: poses and Jacobians of H, T and I on a vector of actuated joints (arm 7 then
hand 12), evaluated with Drake on a private plant context. ``hand_tips_in_hand_frame``
places the tips in the hand frame for a hand posture (the point-cloud generator's grasp).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from drake_hiergrasp.robot.r2 import (
    ARM_JOINTS,
    COUPLED_JOINTS,
    HAND_FRAME,
    HAND_JOINTS,
    INDEX_TIP,
    THUMB_TIP,
)


class R2Kinematics:
    """R2's forward kinematics and Jacobians on a private plant context.

    Works on actuated-joint vectors (arm 7 then hand 12, ``names`` order); passive coupled
    joints follow their drivers, and a driver's Jacobian column includes its followers'.
    Frames are named "H" (hand frame), "T" (thumb tip) and "I" (index tip); for the
    guarded descent also "thumb_distal", "thumb_medial" and "index_distal" (the origins of
    those links, at their proximal joints).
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
            "thumb_distal": plant.GetFrameByName("left_thumb_distal", model),
            "thumb_medial": plant.GetFrameByName("left_thumb_medial", model),
            "index_distal": plant.GetFrameByName("left_index_distal", model),
        }

    def set(self, q_act: np.ndarray) -> None:
        """Sets the actuated joints (and their followers) to ``q_act``."""
        q = self.plant.GetPositions(self.ctx)
        q[self.q_index] = q_act
        for qi, _, slot in self.followers:
            q[qi] = q_act[slot]
        self.plant.SetPositions(self.ctx, q)

    def transform(self, frame: str) -> RigidTransform:
        """X_WF of ``frame`` at the joints last ``set``."""
        return self.frames[frame].CalcPoseInWorld(self.ctx)

    def pose(self, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """(R_WF (3x3), p_WF (3,)) of ``frame`` at the joints last ``set``."""
        X = self.transform(frame)
        return X.rotation().matrix(), X.translation()

    def position(self, frame: str) -> np.ndarray:
        """p_WF of ``frame`` at the joints last ``set``."""
        return self.transform(frame).translation()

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

    def carry(
        self, R_WG: np.ndarray, p_WG: np.ndarray, points_W: Sequence[np.ndarray]
    ) -> list[np.ndarray]:
        """``points_W`` placed relative to the current hand frame H as they are relative to
        a hand at (R_WG, p_WG): X_WH X_WG⁻¹ p for each point."""
        X = self.transform("H") @ RigidTransform(RotationMatrix(R_WG), p_WG).inverse()
        return [X.multiply(p) for p in points_W]

    @staticmethod
    def rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Angular velocity (world) that turns R toward R_target: axis * angle."""
        return rotation_error(R_target, R)


def rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Angular velocity (world) that turns R toward R_target: axis * angle."""
    aa = RotationMatrix(R_target @ R.T).ToAngleAxis()
    return aa.axis() * aa.angle()


def hand_tips_in_hand_frame(plant, model_instance, q_hand) -> dict[str, np.ndarray]:
    """Thumb ('T') and index ('I') tip positions in the hand frame H for hand joints q."""
    ctx = plant.CreateDefaultContext()
    for n, v in zip(HAND_JOINTS, q_hand):
        plant.GetJointByName(n, model_instance).set_angle(ctx, v)
    for passive, driver in COUPLED_JOINTS.items():
        plant.GetJointByName(passive, model_instance).set_angle(
            ctx, plant.GetJointByName(driver, model_instance).get_angle(ctx)
        )
    H = plant.GetFrameByName(HAND_FRAME, model_instance)
    return {
        k: plant.GetFrameByName(f, model_instance).CalcPose(ctx, H).translation()
        for k, f in (("T", THUMB_TIP), ("I", INDEX_TIP))
    }
