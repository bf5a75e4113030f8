"""Our R2 model: structure, forward kinematics against the reference values, reach."""

import subprocess
import sys

import numpy as np
import pytest
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex, RevoluteJoint
from pydrake.solvers import Solve

from drake_hiergrasp.paths import REPO_ROOT
from drake_hiergrasp.robot import r2 as r2mod

# Reference FK check values (shared/reference/r2_left_arm_hand_kinematics.md), metres, in
# the left_wrist_yaw frame at all-zero joints.
ZERO_TIPS = {
    "left_thumb_tip": (0.0610, 0.1421, 0.0038),
    "left_index_tip": (0.2079, 0.0404, -0.0162),
    "left_middle_tip": (0.2157, 0.0025, -0.0162),
    "left_ring_tip": (0.2073, -0.0319, -0.0123),
    "left_little_tip": (0.1923, -0.0576, 0.0026),
}
PINCH = {
    "left_thumb_joint0": -0.6,
    "left_thumb_joint1": 0.7,
    "left_thumb_joint2": 0.6,
    "left_thumb_joint3": 0.6,
    "left_index_joint1": 0.8,
    "left_index_joint2": 0.6,
    "left_index_joint3": 0.6,
}


def _zero_context(plant):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.zeros(plant.num_positions()))
    return context


def test_urdf_is_generated_from_the_writer():
    rc = subprocess.run(
        [sys.executable, str(REPO_ROOT / "tools" / "write_r2_urdf.py"), "--check"]
    ).returncode
    assert rc == 0


def test_joint_actuator_and_coupler_counts(r2_plant):
    plant, r2 = r2_plant
    revolute = [
        plant.get_joint(i)
        for i in plant.GetJointIndices(r2.model)
        if isinstance(plant.get_joint(i), RevoluteJoint)
    ]
    arm = [j for j in revolute if j.name().startswith("left_arm_")]
    hand = [
        j
        for j in revolute
        if j.name().startswith(
            ("left_thumb", "left_index", "left_middle", "left_ring", "left_little")
        )
    ]
    assert len(arm) == 7
    assert len(hand) == 12 + 6  # 12 actuated + 6 coupled passive joints
    assert plant.num_actuators() == 19
    actuated = {
        plant.get_joint_actuator(JointActuatorIndex(i)).joint().name()
        for i in range(plant.num_actuators())
    }
    assert actuated == set(r2mod.ARM_JOINTS) | set(r2mod.HAND_JOINTS)
    assert all(
        plant.get_joint_actuator(JointActuatorIndex(i)).has_controller()
        for i in range(plant.num_actuators())
    )
    assert plant.num_constraints() == 6  # couplers from <mimic>
    # The neck is welded: no neck joint has a degree of freedom.
    assert plant.num_positions() == 7 + 18
    for name in ("left_palm", "left_thumb_tip", "left_index_tip", "asus_rgb_optical_frame"):
        assert plant.HasFrameNamed(name)


@pytest.mark.parametrize("tip", sorted(ZERO_TIPS))
def test_zero_pose_fingertips_match_reference(r2_plant, tip):
    plant, _ = r2_plant
    context = _zero_context(plant)
    p = plant.GetFrameByName(tip).CalcPose(context, plant.GetFrameByName("left_wrist_yaw"))
    residual = np.linalg.norm(p.translation() - np.array(ZERO_TIPS[tip]))
    assert residual < 1e-3, f"{tip} is {residual * 1000:.2f} mm from the reference"


def test_pinch_brings_thumb_and_index_together(r2_plant):
    plant, _ = r2_plant
    context = _zero_context(plant)
    for name, q in PINCH.items():
        plant.GetJointByName(name).set_angle(context, q)
    wrist = plant.GetFrameByName("left_wrist_yaw")
    p_T = plant.GetFrameByName("left_thumb_tip").CalcPose(context, wrist).translation()
    p_I = plant.GetFrameByName("left_index_tip").CalcPose(context, wrist).translation()
    np.testing.assert_allclose(p_T, [0.1133, 0.0286, 0.0575], atol=1e-3)
    np.testing.assert_allclose(p_I, [0.1347, 0.0314, 0.0682], atol=1e-3)
    assert abs(np.linalg.norm(p_T - p_I) - 0.024) < 0.002


def test_arm_ready_pose_matches_reference(r2_plant):
    """R2's SRDF ready pose puts the palm where NASA's model does (their world rotated so
    that the robot faces +x: (x, y) = (-y_A, x_A)); 3.14-vs-pi roundings give ~2 mm."""
    plant, r2 = r2_plant
    context = _zero_context(plant)
    for joint, q in zip(r2.arm_joints, r2mod.ARM_READY_POSE):
        joint.set_angle(context, q)
    p = plant.GetFrameByName("left_palm").CalcPoseInWorld(context).translation()
    np.testing.assert_allclose(p, [0.1706, 0.3683, 0.9562], atol=3e-3)


def test_head_camera_looks_down_55_degrees(r2_plant, default_scenario):
    from drake_hiergrasp.scene.build import camera_pose_in_world, table_top_height

    X_WC = camera_pose_in_world(default_scenario.r2)
    view = X_WC.rotation().matrix()[:, 2]
    assert np.degrees(np.arcsin(-view[2])) == pytest.approx(55.0, abs=0.5)
    top = table_top_height(default_scenario)
    assert X_WC.translation()[2] - top == pytest.approx(0.70, abs=1e-9)


def test_neck_outside_limits_is_a_clear_error():
    with pytest.raises(ValueError, match="r2_neck_joint0 = 30.*outside its limits"):
        r2mod.add_r2(MultibodyPlant(0.0), r2mod.R2Config(neck_deg=[30.0, 0.0, 0.0]))


def _hydroelastic_geometries(hand_contact: str) -> tuple[int, int]:
    """(hydroelastic, all) collision geometries of R2 loaded with ``hand_contact``."""
    from pydrake.geometry import Role, SceneGraph
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.002), DiagramBuilder())
    assert isinstance(scene_graph, SceneGraph)
    r2mod.add_r2(plant, r2mod.R2Config(hand_contact=hand_contact))
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    ids = inspector.GetAllGeometryIds(Role.kProximity)
    props = [inspector.GetProximityProperties(g) for g in ids]
    hydro = sum(p.HasProperty("hydroelastic", "compliance_type") for p in props)
    assert all(
        p.HasProperty("material", "point_contact_stiffness")
        or not p.HasProperty("hydroelastic", "compliance_type")
        for p in props
    )
    return hydro, len(ids)


def test_the_hand_touches_by_point_contact_when_asked():
    hydro, n = _hydroelastic_geometries("hydroelastic")
    assert hydro == 19 and n > hydro  # fingers and palm; the arm's links are point contact
    assert _hydroelastic_geometries("pinch") == (len(r2mod.PINCH_LINKS), n)
    assert _hydroelastic_geometries("point") == (0, n)
    with pytest.raises(ValueError, match="r2.hand_contact is 'soft'; use one of"):
        r2mod.add_r2(MultibodyPlant(0.0), r2mod.R2Config(hand_contact="soft"))
    from drake_hiergrasp.scene.scenario import load_scenario

    assert load_scenario("default", text="r2: {hand_contact: point}").r2.hand_contact == "point"
    with pytest.raises(ValueError, match="r2.hand_contact is 'soft'"):
        load_scenario("default", text="r2: {hand_contact: soft}")


def test_left_hand_reaches_the_working_area(r2_plant, default_scenario):
    """IK puts the palm 8 cm above points spread over the table's working area."""
    from drake_hiergrasp.scene.build import table_top_height

    plant, r2 = r2_plant
    x0, x1, y0, y1 = default_scenario.table.working_area
    z = table_top_height(default_scenario) + 0.08
    targets = [(x, y, z) for x in (x0, (x0 + x1) / 2) for y in (y0, (y0 + y1) / 2, y1)]
    targets.append(((x0 + x1) / 2 + 0.04, (y0 + y1) / 2, z + 0.04))
    arm = r2.arm_position_indices()
    q_default = plant.GetPositions(plant.CreateDefaultContext())
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    palm = plant.GetFrameByName(r2mod.HAND_FRAME)
    for p in targets:
        ik = InverseKinematics(plant, with_joint_limits=True)
        p = np.array(p)
        ik.AddPositionConstraint(palm, np.zeros(3), plant.world_frame(), p - 0.002, p + 0.002)
        q = ik.q()
        others = [i for i in range(plant.num_positions()) if i not in arm]
        ik.prog().AddBoundingBoxConstraint(q_default[others], q_default[others], q[others])
        ik.prog().SetInitialGuess(q, q_default)
        result = Solve(ik.prog())
        assert result.is_success(), f"palm target {p} not reached"
        q_sol = result.GetSolution(q)
        assert (q_sol >= lower - 1e-6).all() and (q_sol <= upper + 1e-6).all()
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, q_sol)
        assert np.linalg.norm(palm.CalcPoseInWorld(context).translation() - p) < 0.004
