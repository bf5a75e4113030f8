"""The Drake diagram: perception LeafSystems' ports, the sequenced controller, grasp trials."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from drake_hiergrasp.control.config import ControllerConfig, HandConfig, PreshapeConfig
from drake_hiergrasp.control.grasp_controller import (
    GraspTargets,
    Mode,
    SequencedGraspController,
    controller_for,
)
from drake_hiergrasp.features.model import grasp_frame
from drake_hiergrasp.robot.r2 import HAND_FRAME, HAND_JOINTS
from drake_hiergrasp.sensing.frame import RgbdFrame
from drake_hiergrasp.systems import (
    GraspPointGenerator,
    HierarchicalFeatureLocator,
    MaskedCnnPerceiver,
    PointCloudGraspGenerator,
    RgbdPlayback,
    targets_with_posture,
)


@pytest.fixture(scope="module")
def cylinder_records(small_dataset):
    from drake_hiergrasp.dataset.store import GraspDataset

    with GraspDataset.open(small_dataset) as ds:
        return [ds[i] for i in ds.select(grasp_type="cylinder", split="single")]


@pytest.fixture(scope="module")
def cylinder_model(small_models):
    from drake_hiergrasp.features.model_io import load_model

    return load_model(small_models["cylinder"])


def _pipeline(frame, model, net, point_cloud=False):
    """Playback → perceiver → locator → generator, as in the trial diagram."""
    b = DiagramBuilder()
    play = b.AddSystem(RgbdPlayback(frame))
    perceiver = b.AddSystem(MaskedCnnPerceiver(net, model.perception))
    for name in ("color_image", "depth_image_32f", "camera_pose", "camera_info"):
        b.Connect(play.GetOutputPort(name), perceiver.GetInputPort(name))
    locator = None
    if point_cloud:
        tips = {"T": np.array([0.12, 0.05, 0.03]), "I": np.array([0.15, -0.03, 0.04])}
        gen = b.AddSystem(PointCloudGraspGenerator(model, tips))
        b.Connect(perceiver.GetOutputPort("perception"), gen.GetInputPort("perception"))
    else:
        locator = b.AddSystem(HierarchicalFeatureLocator(model, net))
        gen = b.AddSystem(GraspPointGenerator(model))
        b.Connect(perceiver.GetOutputPort("perception"), locator.GetInputPort("perception"))
        b.Connect(locator.GetOutputPort("features"), gen.GetInputPort("features"))
    d = b.Build()
    ctx = d.CreateDefaultContext()

    def out(system, port):
        return system.GetOutputPort(port).Eval(system.GetMyContextFromRoot(ctx))

    return perceiver, locator, gen, out


def test_playback_perceiver_locator_generator_ports(cylinder_records, cylinder_model, squeezenet):
    r = cylinder_records[0]
    perceiver, locator, gen, out = _pipeline(r.frame, cylinder_model, squeezenet)
    p = out(perceiver, "perception")
    assert p.error == "" and p.perception is not None
    assert p.perception.mask.sum() > 500
    cloud = out(perceiver, "point_cloud")
    xyz = cloud.xyzs().T
    X_WO = r.X_WO.translation()
    # The object's points lie around the object's true position.
    assert len(xyz) > 300
    assert np.linalg.norm(np.median(xyz, 0)[:2] - X_WO[:2]) < 0.04
    feats = out(locator, "features")
    assert feats.error == ""
    assert {len(v) for v in feats.votes.values()} and all(len(v) >= 3 for v in feats.votes.values())
    targets = out(gen, "targets")
    assert targets.ok and targets.source == "hier-feat"
    # On a training record the targets land near the demonstration.
    gt = {k: r.frame.X_WC.multiply(v) for k, v in r.targets_C.items()}
    assert np.linalg.norm(targets.p_WT - gt["thumb_tip"]) < 0.03
    assert np.linalg.norm(targets.p_WI - gt["index_tip"]) < 0.03
    # The hand orientation comes from the tips and the demonstrated posture.
    R_CH = np.asarray(r.X_CF[HAND_FRAME])[:3, :3]
    R_WH = r.frame.X_WC.rotation().matrix() @ R_CH
    cos = (np.trace(targets.R_WH.T @ R_WH) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < 35
    assert targets.q_preshape.shape == (12,)
    # The targets carry the perceived object for the guarded descent: its true centre lies
    # inside the footprint, its top above the tips, and 20 cm aside is clear.
    ob = targets.obstacle
    assert ob is not None and ob.top > max(targets.p_WT[2], targets.p_WI[2])
    assert ob.clearance(X_WO) < -0.01
    assert ob.clearance(X_WO + [0.0, 0.2, 0.0]) > 0.1


def test_hand_target_from_the_tips_follows_the_demonstrated_placement(cylinder_model):
    # The learned model carries the mean hand placement relative to the tips.
    posture = cylinder_model.posture
    assert posture.p_GH is not None and 0.05 < np.linalg.norm(posture.p_GH) < 0.25
    p_T, p_I, p_H = np.array([0.6, 0.2, 0.9]), np.array([0.6, 0.28, 0.9]), np.array([0.5, 0, 1])
    paper = targets_with_posture(cylinder_model, p_H, p_T, p_I, "hier-feat")
    np.testing.assert_allclose(paper.p_WH, p_H)
    tips = targets_with_posture(cylinder_model, p_H, p_T, p_I, "hier-feat", hand_from_tips=1)
    expected = (p_T + p_I) / 2 + grasp_frame(p_T, p_I, np.array([0, 0, 1.0])) @ posture.p_GH
    np.testing.assert_allclose(tips.p_WH, expected)
    half = targets_with_posture(cylinder_model, p_H, p_T, p_I, "hier-feat", hand_from_tips=0.5)
    np.testing.assert_allclose(half.p_WH, (p_H + expected) / 2)
    np.testing.assert_allclose(tips.R_WH, paper.R_WH)


def test_grasp_types_have_their_own_controller_defaults():
    # Cylinders are enveloped: the hand comes in more open; cuboids are pinched with the
    # tips opened wider and the fingers the pinch does not use curled out of the way.
    cyl, box = controller_for("cylinder"), controller_for("cuboid")
    cyl, box = cyl.preshape, box.preshape
    assert cyl.approach_flexion < 1 and box.approach_flexion == 1
    assert box.opening > cyl.opening > 0
    assert set(box.tucked) == {"left_ring_joint0", "left_little_joint0"} and not cyl.tucked
    assert all(1.5 < a < 2.9 for a in box.tucked.values())


def test_tucked_fingers_override_the_preshape_and_bad_names_fail(r2_plant):
    plant, r2 = r2_plant
    model = r2.model
    cfg = ControllerConfig(preshape=PreshapeConfig(tucked={"left_ring_joint0": 1.9}))
    ctrl = SequencedGraspController(plant, model, cfg)
    q = ctrl.sequencer.tuck(np.zeros(len(HAND_JOINTS)))
    assert q[HAND_JOINTS.index("left_ring_joint0")] == 1.9 and np.count_nonzero(q) == 1
    with pytest.raises(ValueError, match="not hand joints"):
        bad = ControllerConfig(preshape=PreshapeConfig(tucked={"left_wrist": 1.0}))
        SequencedGraspController(plant, model, bad)


def test_point_cloud_generator_centres_the_grasp_on_the_cloud(
    cylinder_records, cylinder_model, squeezenet
):
    r = cylinder_records[1]
    perceiver, _, gen, out = _pipeline(r.frame, cylinder_model, squeezenet, point_cloud=True)
    t = out(gen, "targets")
    assert t.ok and t.source == "point-cloud"
    centre = np.mean(out(perceiver, "point_cloud").xyzs().T, axis=0)
    np.testing.assert_allclose((t.p_WT + t.p_WI) / 2, centre, atol=1e-3)
    # Thumb and index lie across the camera's horizontal viewing direction (T → I away).
    view = centre - r.frame.X_WC.translation()
    assert (t.p_WI - t.p_WT)[:2] @ view[:2] > 0
    assert t.obstacle is not None and t.obstacle.clearance(centre) < -0.01


def test_empty_depth_travels_down_as_a_reason(cylinder_records, cylinder_model, squeezenet):
    r = cylinder_records[0]
    bad = RgbdFrame(r.frame.color, np.full_like(r.frame.depth, np.nan), r.frame.K, r.frame.X_WC)
    perceiver, locator, gen, out = _pipeline(bad, cylinder_model, squeezenet)
    p = out(perceiver, "perception")
    assert p.perception is None and "depth" in p.error
    assert out(locator, "features").error
    t = out(gen, "targets")
    assert not t.ok and "depth" in t.reason


def _controller_sim(targets: GraspTargets, config: ControllerConfig | None = None):
    from drake_hiergrasp.control.position import add_gravity_compensation
    from drake_hiergrasp.scene.build import build_scene
    from drake_hiergrasp.scene.scenario import load_scenario

    scenario = load_scenario("default", text="objects: []")
    scene = build_scene(scenario)
    b, plant = scene.builder, scene.plant
    q0 = np.array(list(scenario.r2.arm_initial) + list(scenario.r2.hand_initial))
    ctrl = b.AddSystem(SequencedGraspController(plant, scene.r2.model, config, q0))
    src = b.AddSystem(ConstantValueSource(AbstractValue.Make(targets)))
    b.Connect(src.get_output_port(), ctrl.targets_input_port())
    b.Connect(plant.get_state_output_port(scene.r2.model), ctrl.state_input_port())
    b.Connect(
        ctrl.GetOutputPort("desired_state"), plant.get_desired_state_input_port(scene.r2.model)
    )
    add_gravity_compensation(b, scene)
    sim = Simulator(b.Build())
    return sim, plant, ctrl


@pytest.mark.slow
def test_controller_converges_on_a_reachable_target():
    p_WH = np.array([0.45, 0.12, 0.90])
    targets = GraspTargets(p_WH, p_WH + [0.10, 0.06, -0.03], p_WH + [0.14, 0.0, -0.03])
    cfg = ControllerConfig(hand=HandConfig(timeout=0.5))
    sim, plant, ctrl = _controller_sim(targets, cfg)
    ctx = sim.get_mutable_context()
    cc = ctrl.GetMyContextFromRoot(ctx)
    sim.Initialize()
    while ctx.get_time() < 8 and ctrl.mode(cc) == Mode.ARM:
        sim.AdvanceTo(ctx.get_time() + 0.1)
    assert ctrl.mode(cc) == Mode.HAND, ctrl.status(cc)
    p = plant.GetFrameByName(HAND_FRAME).CalcPoseInWorld(plant.GetMyContextFromRoot(ctx))
    assert np.linalg.norm(p.translation() - p_WH) < 0.015
    # The mode output port tells the same.
    assert ctrl.GetOutputPort("mode").Eval(cc)[0] == Mode.HAND


def test_the_controller_outputs_follow_its_state():
    """The outputs are cached on the sequencer's state: each read after an update gives the
    new command, and between updates the same one."""
    p_WH = np.array([0.45, 0.12, 0.90])
    sim, _, ctrl = _controller_sim(GraspTargets(p_WH, p_WH + [0.1, 0.06, -0.03], p_WH))
    ctx = sim.get_mutable_context()
    cc = ctrl.GetMyContextFromRoot(ctx)
    sim.Initialize()
    port = ctrl.GetOutputPort("desired_state")
    first = port.Eval(cc).copy()
    np.testing.assert_array_equal(port.Eval(cc), first)
    sim.AdvanceTo(0.25)
    later = port.Eval(cc)
    q_d = ctrl._sequencer_state(cc).q_d
    assert np.abs(later - first).max() > 1e-3  # the arm is on its way
    np.testing.assert_array_equal(later[:19], q_d[ctrl._act_order])
    assert ctrl.GetOutputPort("mode").Eval(cc)[0] == Mode.ARM
    assert ctrl.GetOutputPort("phi").Eval(cc)[0] == ctrl._sequencer_state(cc).phi


def test_trials_take_their_own_contact_model_and_hand_contact():
    from drake_hiergrasp.trials import TrialConfig, trial_scenario

    assert trial_scenario(TrialConfig()).plant_config.contact_model == (
        "hydroelastic_with_fallback"
    )
    hydro = trial_scenario(TrialConfig(contact_model="hydroelastic"))
    assert hydro.plant_config.contact_model == "hydroelastic"
    kept = trial_scenario(TrialConfig(contact_model=None))
    assert kept.plant_config.contact_model == "hydroelastic_with_fallback"
    with pytest.raises(ValueError, match="contact_model is 'soft'; use one of"):
        trial_scenario(TrialConfig(contact_model="soft"))
    assert trial_scenario(TrialConfig()).r2.hand_contact == "pinch"
    assert trial_scenario(TrialConfig(hand_contact="point")).r2.hand_contact == "point"
    with pytest.raises(ValueError, match="hand_contact is 'soft'; use one of"):
        trial_scenario(TrialConfig(hand_contact="soft"))


def test_controller_fails_at_once_on_an_unreachable_target():
    p = np.array([1.5, 0.1, 0.9])  # beyond the table, out of the left arm's reach
    sim, _, ctrl = _controller_sim(GraspTargets(p, p, p))
    sim.Initialize()
    cc = ctrl.GetMyContextFromRoot(sim.get_context())
    assert ctrl.mode(cc) == Mode.FAILED
    assert "unreachable target" in ctrl.status(cc)
    none = GraspTargets.none("no features: too few features fired")
    sim, _, ctrl = _controller_sim(none)
    sim.Initialize()
    cc = ctrl.GetMyContextFromRoot(sim.get_context())
    assert ctrl.mode(cc) == Mode.FAILED and "no features" in ctrl.status(cc)


def test_trial_refuses_a_model_of_another_type_and_a_missing_file(
    cylinder_model, squeezenet, tmp_path
):
    from drake_hiergrasp.trials import TrialConfig, run_trial

    res = run_trial(TrialConfig(object_name="cracker_box"), cylinder_model, squeezenet)
    assert not res.success and res.reason.startswith("wrong model")
    res = run_trial(TrialConfig(model_path=str(tmp_path / "none.npz")))
    assert not res.success and "no model file" in res.reason


@pytest.mark.slow
@pytest.mark.parametrize("hand_contact", ["hydroelastic", "pinch", "point"])
def test_end_to_end_trial_lifts_the_object(
    cylinder_records, cylinder_model, squeezenet, tmp_path, hand_contact
):
    """Render, perceive, trace, vote, pre-shape, close and lift: the object must rise 10 cm
    and stay in the hand (a training object of the small dataset, at a demonstrated pose),
    whether the hand touches hydroelastically or by point contact."""
    from drake_hiergrasp.scene.objects import load_object_set
    from drake_hiergrasp.trials import TrialConfig, placed_object, run_trial

    r = cylinder_records[0]
    spec = load_object_set("training")[r.object_name]
    html = tmp_path / "trial.html"
    cfg = TrialConfig(
        object_name=r.object_name,
        object_set="training",
        pose=placed_object(spec, r.X_WO),
        html=str(html),
        hand_contact=hand_contact,
    )
    res = run_trial(cfg, cylinder_model, squeezenet)
    assert res.success, res.reason
    assert res.lift >= 0.10
    assert [m for _, m in res.modes] == ["arm", "hand", "close", "lift", "done"]
    assert html.stat().st_size > 10_000 and "meshcat" in html.read_text()[:5000].lower()
