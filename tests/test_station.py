"""The grasp station's named ports, a user's own controller and grasp-point generator wired to
it by name, and the generator registry."""

import numpy as np
import pytest
from pydrake.geometry import QueryObject
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.systems.sensors import CameraInfo, ImageDepth32F, ImageLabel16I, ImageRgba8U

from drake_hiergrasp.control.position import desired_state
from drake_hiergrasp.control.sequencer import GraspTargets, Mode
from drake_hiergrasp.grasping import (
    GRASP_TARGETS,
    constant_targets,
    grasp_generator_names,
    make_grasp_generator,
    register_grasp_generator,
)
from drake_hiergrasp.robot.r2 import HAND_FRAME
from drake_hiergrasp.station import connect_by_name, make_grasp_station, port_names
from drake_hiergrasp.trials import TrialConfig, build_grasp_diagram, run_trial, trial_scenario

# A reachable hand target in front of R2, above the table (no object there).
P_WH = np.array([0.45, 0.12, 0.90])
REACHABLE = GraspTargets(P_WH, P_WH + [0.10, 0.06, -0.03], P_WH + [0.14, 0.0, -0.03])


@pytest.fixture(scope="module")
def small_camera_scenario():
    """The trial scenario of the default object with a small head-camera image (fast renders)."""
    scenario = trial_scenario(TrialConfig())
    scenario.camera.width, scenario.camera.height = 160, 120
    return scenario


@pytest.fixture(scope="module")
def station(small_camera_scenario):
    return make_grasp_station(small_camera_scenario)


def test_station_exports_named_ports_of_the_right_types(station, small_camera_scenario):
    names = port_names(station)
    assert names["inputs"] == ["r2.desired_state"]
    assert set(names["outputs"]) == {
        "head_camera.color_image",
        "head_camera.depth_image_32f",
        "head_camera.label_image",
        "head_camera.camera_pose",
        "head_camera.camera_info",
        "r2.state",
        "body_poses",
        "contact_results",
        "query_object",
    }
    ctx = station.CreateDefaultContext()

    def out(name):
        return station.GetOutputPort(name).Eval(ctx)

    color, depth = out("head_camera.color_image"), out("head_camera.depth_image_32f")
    assert isinstance(color, ImageRgba8U) and (color.width(), color.height()) == (160, 120)
    assert isinstance(depth, ImageDepth32F) and depth.height() == 120
    assert isinstance(out("head_camera.label_image"), ImageLabel16I)
    # The table is 70 cm below the camera: the image's depths are around that.
    d = depth.data[:, :, 0]
    assert 0.6 < np.median(d[np.isfinite(d)]) < 1.6
    info = out("head_camera.camera_info")
    assert isinstance(info, CameraInfo) and (info.width(), info.height()) == (160, 120)
    X_WC = out("head_camera.camera_pose")
    assert isinstance(X_WC, RigidTransform)
    # The camera looks down at the table (optical z has a downward component).
    assert X_WC.rotation().matrix()[2, 2] < -0.3
    plant, r2 = station.plant, station.scene.r2.model
    assert out("r2.state").shape == (plant.num_multibody_states(r2),)
    np.testing.assert_allclose(
        out("r2.state"), plant.GetPositionsAndVelocities(plant.CreateDefaultContext(), r2)
    )
    poses = out("body_poses")
    body = station.scene.object_bodies["tumbler"]
    np.testing.assert_allclose(
        poses[int(body.index())].translation(),
        station.scene.X_WO_initial["tumbler"].translation(),
    )
    assert isinstance(out("contact_results"), ContactResults)
    assert isinstance(out("query_object"), QueryObject)
    assert station.GetInputPort("r2.desired_state").size() == 2 * plant.num_actuators(r2)


def test_a_users_own_controller_holds_r2_through_the_station(small_camera_scenario):
    """Like Drake's hardware_sim tests: the station and a user's controller (here R2's
    initial joint positions held), wired by port name, for a fraction of a second."""
    b = DiagramBuilder()
    station = b.AddSystem(make_grasp_station(small_camera_scenario))
    plant, r2 = station.plant, station.scene.r2.model
    x0 = plant.GetPositionsAndVelocities(plant.CreateDefaultContext(), r2)
    sc = small_camera_scenario
    hold = b.AddSystem(
        ConstantVectorSource(desired_state(plant, sc.r2.arm_initial, sc.r2.hand_initial))
    )
    hold.set_name("my_controller")
    b.Connect(hold.get_output_port(), station.GetInputPort("r2.desired_state"))
    diagram = b.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(0.25)
    sc_ctx = station.GetMyContextFromRoot(sim.get_context())
    x = station.GetOutputPort("r2.state").Eval(sc_ctx)
    nq = plant.num_positions(r2)
    # PD + gravity feed-forward hold R2 where it started: the arm within 0.1 mrad per joint,
    # the hand's joints within 5 mrad.
    err = np.abs(x[:nq] - x0[:nq])
    assert err[:7].max() < 1e-4 and err.max() < 5e-3
    # The object rests on the table.
    body = station.scene.object_bodies["tumbler"]
    p = station.GetOutputPort("body_poses").Eval(sc_ctx)[int(body.index())].translation()
    np.testing.assert_allclose(p, station.scene.X_WO_initial["tumbler"].translation(), atol=2e-3)
    dot = diagram.GetGraphvizString(max_depth=1)
    assert "grasp_station" in dot and "my_controller" in dot


def test_a_registered_generator_runs_a_trial_through_build_grasp_diagram():
    """A user's generator (constant targets, no model, no camera) takes the perception's
    place; the controller moves R2's hand toward its target."""
    register_grasp_generator("test-constant", lambda inputs: constant_targets(REACHABLE))
    assert {"hier-feat", "point-cloud", "oracle", "test-constant"} <= set(grasp_generator_names())
    cfg = TrialConfig(method="test-constant", max_time=0.4)
    g = build_grasp_diagram(cfg)
    sim = Simulator(g.diagram)
    ctx = sim.get_mutable_context()
    cc = g.controller.GetMyContextFromRoot(ctx)
    hand = g.station.plant.GetFrameByName(HAND_FRAME)
    pc = g.station.plant.GetMyContextFromRoot(ctx)
    d0 = np.linalg.norm(hand.CalcPoseInWorld(pc).translation() - P_WH)
    sim.Initialize()
    assert g.controller.mode(cc) == Mode.ARM
    np.testing.assert_allclose(g.controller.targets(cc).p_WH, P_WH)
    sim.AdvanceTo(0.4)
    d = np.linalg.norm(hand.CalcPoseInWorld(pc).translation() - P_WH)
    assert d < d0 - 0.01, (d0, d)
    dot = g.diagram.GetGraphvizString(max_depth=1)
    for name in ("grasp_station", "constant_targets", "sequenced_grasp_controller"):
        assert name in dot
    # run_trial goes the same way, and the judge says why a 0.4 s trial failed.
    res = run_trial(cfg)
    assert not res.success and res.reason.startswith("timed out after 0.4 s in the arm phase")
    np.testing.assert_allclose(res.targets["hand_frame"], P_WH)


def test_registry_refuses_unknown_and_duplicate_names_and_wrong_systems():
    with pytest.raises(ValueError, match="choose from .*hier-feat.*point-cloud.*oracle"):
        make_grasp_generator("no-such-method", None)
    res = run_trial(TrialConfig(method="no-such-method"))
    assert not res.success and "unknown trial method 'no-such-method'" in res.reason
    with pytest.raises(ValueError, match="already registered"):
        register_grasp_generator("hier-feat", lambda inputs: constant_targets(REACHABLE))
    register_grasp_generator("test-no-output", lambda inputs: ConstantVectorSource([0.0]))
    with pytest.raises(ValueError, match=GRASP_TARGETS):
        make_grasp_generator("test-no-output", None)
    # hier-feat without a model says what to give.
    res = run_trial(TrialConfig(method="hier-feat"))
    assert not res.success and "needs a trained model" in res.reason
    # Oracle without targets, too.
    res = run_trial(TrialConfig(method="oracle"))
    assert not res.success and "oracle_targets" in res.reason


def test_connect_by_name_names_a_missing_port(small_camera_scenario):
    from drake_hiergrasp.systems import HierarchicalFeatureLocator

    b = DiagramBuilder()
    s = b.AddSystem(make_grasp_station(small_camera_scenario))
    locator = b.AddSystem(HierarchicalFeatureLocator(None, None))
    with pytest.raises(KeyError, match="needs the input 'perception'.*it outputs: head_camera"):
        connect_by_name(b, s, locator)
