"""R2's joint and frame names, without Drake: the arm, the hand and the hand's coupled
joints, the frames the package refers to, and where the palm is in the hand frame.

Plain data, so that code with no plant (the grasp sequencer, feature learning, their tests)
can name joints and frames; ``drake_hiergrasp.robot.r2`` re-exports them.
"""

import numpy as np

ARM_JOINTS: tuple[str, ...] = tuple(f"left_arm_joint{i}" for i in range(7))
"""The 7 revolute joints of the left arm, shoulder to wrist."""

HAND_JOINTS: tuple[str, ...] = (
    "left_thumb_joint0",  # roll
    "left_thumb_joint1",  # proximal
    "left_thumb_joint2",  # medial
    "left_thumb_joint3",  # distal
    "left_index_joint0",  # yaw
    "left_index_joint1",  # proximal
    "left_index_joint2",  # medial (drives the distal joint)
    "left_middle_joint0",
    "left_middle_joint1",
    "left_middle_joint2",
    "left_ring_joint0",  # drives ring medial and distal
    "left_little_joint0",  # drives little medial and distal
)
"""The 12 actuated joints of the left hand."""

COUPLED_JOINTS: dict[str, str] = {
    "left_index_joint3": "left_index_joint2",
    "left_middle_joint3": "left_middle_joint2",
    "left_ring_joint1": "left_ring_joint0",
    "left_ring_joint2": "left_ring_joint0",
    "left_little_joint1": "left_little_joint0",
    "left_little_joint2": "left_little_joint0",
}
"""Passive hand joints and the actuated joint each one follows (gear ratio 1)."""

HAND_FRAME = "left_palm"
"""The hand frame H."""
THUMB_TIP = "left_thumb_tip"
INDEX_TIP = "left_index_tip"
FINGERTIPS = (
    "left_thumb_tip",
    "left_index_tip",
    "left_middle_tip",
    "left_ring_tip",
    "left_little_tip",
)
WRIST_FRAME = "left_wrist_yaw"
CAMERA_FRAME = "asus_rgb_optical_frame"
"""The head camera's optical frame C."""

PALM_CENTER_H = np.array([0.07, 0.0, -0.01])
"""The centre of R2's palm surface in the hand frame H (m)."""
