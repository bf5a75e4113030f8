"""Joint-position control of R2: desired joint positions in, PD + gravity in the plant."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_hiergrasp.control.gravity import GravityCompensation
from drake_hiergrasp.robot.r2 import ARM_JOINTS, HAND_JOINTS, actuator_joint_names


def desired_state(plant, q_arm, q_hand) -> np.ndarray:
    """The plant's desired-state vector [q_d; v_d = 0] in actuator order."""
    q = dict(zip(ARM_JOINTS, q_arm)) | dict(zip(HAND_JOINTS, q_hand))
    names = actuator_joint_names(plant)
    missing = [n for n in names if n not in q]
    if missing:
        raise ValueError(f"no desired position for actuated joints {missing}")
    return np.concatenate([[q[n] for n in names], np.zeros(len(names))])


def add_gravity_compensation(builder: DiagramBuilder, scene) -> GravityCompensation:
    """Connects a GravityCompensation feed-forward to the plant's actuation input."""
    plant = scene.plant
    gravity = builder.AddSystem(GravityCompensation(plant))
    gravity.set_name("gravity_compensation")
    builder.Connect(plant.get_state_output_port(), gravity.GetInputPort("state"))
    builder.Connect(gravity.GetOutputPort("actuation"), plant.get_actuation_input_port())
    return gravity


def add_constant_joint_command(builder: DiagramBuilder, scene, q_arm, q_hand):
    """Holds R2 at fixed joint positions (PD + gravity); returns the command source."""
    add_gravity_compensation(builder, scene)
    source = builder.AddSystem(ConstantVectorSource(desired_state(scene.plant, q_arm, q_hand)))
    source.set_name("joint_command")
    builder.Connect(
        source.get_output_port(), scene.plant.get_desired_state_input_port(scene.r2.model)
    )
    return source
