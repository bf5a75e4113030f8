"""PD + gravity joint control of R2 in a real Drake simulation."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_hiergrasp.control.position import add_constant_joint_command
from drake_hiergrasp.robot.r2 import ARM_READY_POSE
from drake_hiergrasp.scene.build import build_scene
from drake_hiergrasp.scene.scenario import load_scenario


def _simulate(q_arm, q_hand, seconds=2.0):
    scene = build_scene(load_scenario("default"))
    add_constant_joint_command(scene.builder, scene, q_arm, q_hand)
    diagram = scene.builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(seconds)
    context = scene.plant.GetMyContextFromRoot(simulator.get_context())
    return scene, context


@pytest.mark.slow
def test_arm_holds_a_joint_command_within_one_degree():
    q_arm = ARM_READY_POSE + np.array([0.15, -0.1, 0.1, 0.2, -0.1, 0.1, 0.1])
    scene, context = _simulate(q_arm, np.zeros(12))
    q = np.array([j.get_angle(context) for j in scene.r2.arm_joints])
    assert np.abs(np.degrees(q - q_arm)).max() < 1.0
    v = scene.plant.GetVelocities(context)
    assert np.abs(v).max() < 0.05


@pytest.mark.slow
def test_closing_the_hand_on_nothing_is_stable():
    q_hand = np.array([-0.6, 1.2, 1.0, 1.0, 0.0, 1.4, 1.4, 0.0, 1.4, 1.4, 2.5, 2.5])
    scene, context = _simulate(ARM_READY_POSE, q_hand)
    q = scene.plant.GetPositions(context)
    assert np.isfinite(q).all()
    q_h = np.array([j.get_angle(context) for j in scene.r2.hand_joints])
    assert np.abs(q_h - q_hand).max() < np.radians(3)
    # Couplers: the passive distal joints follow their drivers.
    plant = scene.plant
    assert plant.GetJointByName("left_index_joint3").get_angle(context) == pytest.approx(
        q_hand[6], abs=0.02
    )
    assert plant.GetJointByName("left_ring_joint2").get_angle(context) == pytest.approx(
        q_hand[10], abs=0.02
    )
