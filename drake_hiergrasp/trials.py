"""Simulated grasp trials: the whole diagram, one object, perceive → pre-shape → close → lift.

``build_grasp_diagram`` reads like the data flow of ``../shared/DESIGN.md``: the scene
(R2, table, object), the head camera, the masked CNN perceiver, the hierarchical-feature
locator and the grasp-point generator (or, for ``method="point-cloud"``, the point-cloud
generator in their place, nothing else changed), the sequenced controller, gravity
feed-forward, and optionally meshcat. ``run_trial`` simulates it (``simulate_trial``, which
logs the object's pose, the controller's mode and the contacts: a ``TrialLog``), then judges
the log (``judge``, pure: success and the reason).

Physics (``Scenario.plant_config``): a discrete MultibodyPlant with the SAP solver (needed by
the hand's coupler constraints), 5 ms steps in trials (``TrialConfig.time_step``; scenes
default to 2 ms), hydroelastic contact with a point-contact fallback; fingers and palm compliant at 1e6 Pa, objects 5e6 Pa, the table rigid; object
masses 0.15-0.40 kg and friction 0.8-0.9 (``models/objects/novel.yaml``), table 0.8;
phalanges 20 g; PD actuators integrated implicitly by the plant (DESIGN.md, "Measured").

Success (paper Section V, made measurable, ``drake_hiergrasp.judging.judge``): the object
ends at least ``lift_success`` (10 cm) above where it started and still touches the hand
``hold_time`` (2 s) after the lift. Failure reasons: no features / perception failed,
unreachable target, controller did not converge, knocked over, object slipped, wrong model.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import ConstantValueSource

from drake_hiergrasp.control.grasp_controller import (
    ControllerConfig,
    GraspTargets,
    Mode,
    SequencedGraspController,
    controller_for,
)
from drake_hiergrasp.control.position import add_gravity_compensation
from drake_hiergrasp.features.model import GraspModel
from drake_hiergrasp.features.model_io import ModelFileError, load_model
from drake_hiergrasp.judging import (  # TrialResult and judge: callers import them here too
    SAMPLE_PERIOD,
    TrialLog,
    TrialResult,
    TrialSample,
    judge,
)
from drake_hiergrasp.perception.backbones import Backbone, make_backbone
from drake_hiergrasp.robot.kinematics import hand_tips_in_hand_frame
from drake_hiergrasp.robot.r2 import HAND_FRAME
from drake_hiergrasp.scene.build import build_scene
from drake_hiergrasp.scene.build import placed_object as placed_object  # callers import it here
from drake_hiergrasp.scene.contacts import robot_contact
from drake_hiergrasp.scene.objects import ObjectSpec, SceneError, load_object_set
from drake_hiergrasp.scene.scenario import PlacedObject, Scenario, load_scenario
from drake_hiergrasp.sensing.rgbd import add_rgbd_sensor
from drake_hiergrasp.systems import (
    GraspPointGenerator,
    HierarchicalFeatureLocator,
    MaskedCnnPerceiver,
    PointCloudGraspGenerator,
)
from drake_hiergrasp.visualization import add_meshcat, draw_targets, save_recording

TRIAL_METHODS = ("hier-feat", "point-cloud")
"""The methods of the paper's Table III ('oracle' also exists, for diagnosis)."""


def demonstration_targets(record, model: GraspModel) -> GraspTargets:
    """A dataset record's demonstrated hand frame, tips and hand orientation as targets,
    pre-shaped as the model's posture (an 'oracle' grasp-point generator)."""
    X_WC = record.frame.X_WC
    R_WH = X_WC.rotation().matrix() @ np.asarray(record.X_CF[HAND_FRAME])[:3, :3]
    q = None if model.posture is None else np.asarray(model.posture.q_hand, float)
    return GraspTargets(
        X_WC.multiply(record.p_CH),
        X_WC.multiply(record.p_CT),
        X_WC.multiply(record.p_CI),
        R_WH,
        q,
        source="oracle",
    )


@dataclass
class TrialConfig:
    """One grasp trial."""

    object_name: str = "tumbler"
    object_set: str = "novel"
    pose: PlacedObject | None = None
    """Where the object rests (None: the scenario's first object, or a default pose)."""
    model_path: str = ""
    """A trained model of the object's grasp type (``hiergrasp train``)."""
    method: str = "hier-feat"
    """'hier-feat' or 'point-cloud' (the grasp-point generator swapped, nothing else)."""
    scenario: str = "default"
    hand_from_tips: float = 1.0
    """hier-feat: how much the hand target follows the predicted tips rather than its own
    features (``drake_hiergrasp.systems.targets_with_posture``)."""
    controller: ControllerConfig | None = None
    """None: the object type's default (``controller_for``)."""
    max_time: float = 20.0
    """Simulated seconds before the trial is called off (s)."""
    lift_success: float = 0.10
    """The object must end this much higher than it started (m)."""
    meshcat: bool = False
    """Live meshcat (targets and features drawn as spheres)."""
    html: str = ""
    """Write a standalone meshcat HTML recording of the trial here (implies meshcat)."""
    time_step: float | None = 0.005
    """The plant's time step for trials (s); None keeps the scenario's (2 ms). At 5 ms a
    trial runs 1.3-1.6x faster than real time on 2 cores, at 2 ms 0.55-0.85x, and the
    grasps benchmarked held at both (``benchmarks/bench_trial.py``; DESIGN.md measured
    10/10 holds at 5 ms too)."""
    oracle_targets: GraspTargets | None = None
    """For ``method="oracle"``: given targets (e.g. a demonstration's) take the grasp-point
    generator's place, to measure the controller and physics alone."""


def trial_scenario(config: TrialConfig) -> Scenario:
    base = load_scenario(config.scenario)
    pose = config.pose or PlacedObject(name=config.object_name)
    pose = dataclasses.replace(pose, name=config.object_name)
    scenario = dataclasses.replace(base, object_set=config.object_set, objects=[pose])
    if config.time_step is not None:
        scenario.plant_config = copy.deepcopy(scenario.plant_config)
        scenario.plant_config.time_step = config.time_step
    return scenario


@dataclass
class GraspDiagram:
    """The built diagram and handles to its parts."""

    diagram: object
    scene: object
    controller: SequencedGraspController
    generator: object
    locator: HierarchicalFeatureLocator | None
    meshcat: Meshcat | None
    spec: ObjectSpec


def build_grasp_diagram(
    config: TrialConfig,
    model: GraspModel | None = None,
    backbone: Backbone | None = None,
    meshcat: Meshcat | None = None,
) -> GraspDiagram:
    """Scene → head camera → perceiver → locator → grasp points → controller → plant."""
    scenario = trial_scenario(config)
    scene = build_scene(scenario)
    b, plant = scene.builder, scene.plant
    spec = load_object_set(scenario.object_set)[config.object_name]
    if model is None:
        model = load_model(config.model_path)
    backbone = backbone or make_backbone(model.backbone, roles=tuple(model.roles))

    camera = add_rgbd_sensor(b, scene)
    perceiver = b.AddSystem(MaskedCnnPerceiver(backbone, model.perception))
    perceiver.set_name("masked_cnn_perceiver")
    info = b.AddSystem(
        ConstantValueSource(
            AbstractValue.Make(camera.default_color_render_camera().core().intrinsics())
        )
    )
    b.Connect(camera.color_image_output_port(), perceiver.GetInputPort("color_image"))
    b.Connect(camera.depth_image_32F_output_port(), perceiver.GetInputPort("depth_image_32f"))
    b.Connect(camera.body_pose_in_world_output_port(), perceiver.GetInputPort("camera_pose"))
    b.Connect(info.get_output_port(), perceiver.GetInputPort("camera_info"))

    locator = None
    if config.method == "hier-feat":
        locator = b.AddSystem(HierarchicalFeatureLocator(model, backbone))
        locator.set_name("hierarchical_feature_locator")
        generator = b.AddSystem(GraspPointGenerator(model, config.hand_from_tips))
        generator.set_name("grasp_point_generator")
        b.Connect(perceiver.GetOutputPort("perception"), locator.get_input_port(0))
        b.Connect(locator.get_output_port(0), generator.get_input_port(0))
    elif config.method == "point-cloud":
        if model.posture is None:
            raise ModelFileError("the model carries no hand posture; retrain it")
        tips = hand_tips_in_hand_frame(plant, scene.r2.model, model.posture.q_hand)
        generator = b.AddSystem(PointCloudGraspGenerator(model, tips))
        generator.set_name("point_cloud_grasp_generator")
        b.Connect(perceiver.GetOutputPort("perception"), generator.get_input_port(0))
    elif config.method == "oracle" and config.oracle_targets is not None:
        generator = b.AddSystem(ConstantValueSource(AbstractValue.Make(config.oracle_targets)))
        generator.set_name("oracle_targets")
    else:
        raise ValueError(f"unknown trial method '{config.method}'; choose from {TRIAL_METHODS}")

    q0 = np.array(list(scenario.r2.arm_initial) + list(scenario.r2.hand_initial))
    controller = b.AddSystem(
        SequencedGraspController(
            plant,
            scene.r2.model,
            config.controller or controller_for(spec.grasp_type),
            q0,
            scene.scene_graph.model_inspector(),
        )
    )
    b.Connect(plant.get_contact_results_output_port(), controller.GetInputPort("contact_results"))
    controller.set_name("sequenced_grasp_controller")
    b.Connect(generator.get_output_port(0), controller.targets_input_port())
    b.Connect(plant.get_state_output_port(), controller.plant_state_input_port())
    b.Connect(
        controller.GetOutputPort("desired_state"),
        plant.get_desired_state_input_port(scene.r2.model),
    )
    add_gravity_compensation(b, scene)
    if config.meshcat or config.html:
        meshcat = meshcat or Meshcat()
        add_meshcat(b, scene, meshcat)
    diagram = b.Build()
    diagram.set_name("grasp_trial")
    return GraspDiagram(diagram, scene, controller, generator, locator, meshcat, spec)


def _off_table(p_WO: np.ndarray, table_top_z: float) -> bool:
    """Pushed off the table: the trial stops before the object falls for ever (or, caught
    on the table's edge under stiff contact, the simulation diverges)."""
    return p_WO[2] < table_top_z - 0.02 or not np.all(np.isfinite(p_WO))


def simulate_trial(
    config: TrialConfig,
    model: GraspModel | None = None,
    backbone: Backbone | None = None,
    meshcat: Meshcat | None = None,
) -> TrialLog:
    """Builds and simulates one trial and logs what happened; never raises for a trial that
    cannot be set up (see ``TrialLog.setup_error``)."""
    t_start = time.perf_counter()
    log = TrialLog(config.object_name, config.method)
    try:
        if model is None:
            model = load_model(config.model_path)
        spec = load_object_set(config.object_set)[config.object_name]
        if spec.grasp_type != model.object_type:
            log.setup_error = (
                f"wrong model: it was trained on {model.object_type}s and "
                f"'{spec.name}' is a {spec.grasp_type}"
            )
            return log
        g = build_grasp_diagram(config, model, backbone, meshcat)
    except (ModelFileError, SceneError, KeyError, ValueError) as e:
        log.setup_error = f"cannot set up the trial: {e}"
        return log
    plant, ctrl = g.scene.plant, g.controller
    sim = Simulator(g.diagram)
    ctx = sim.get_mutable_context()
    pc = plant.GetMyContextFromRoot(ctx)
    cc = ctrl.GetMyContextFromRoot(ctx)
    body = g.scene.object_bodies[config.object_name]
    X0 = body.EvalPoseInWorld(pc)
    log.p_WO_start, log.R_WO_start = X0.translation(), X0.rotation().matrix()
    if g.meshcat is not None and config.html:
        g.meshcat.StartRecording(set_visualizations_while_recording=False)
    t0 = time.perf_counter()
    sim.Initialize()  # the controller pulls the targets: render, perceive, trace, vote
    log.perception_time = time.perf_counter() - t0
    targets = ctrl.targets(cc)
    if g.meshcat is not None and targets.ok:
        feats = (
            g.locator.get_output_port(0).Eval(g.locator.GetMyContextFromRoot(ctx))
            if (g.locator is not None)
            else None
        )
        draw_targets(g.meshcat, targets, feats)

    inspector = g.scene.scene_graph.model_inspector()
    robot = set(plant.GetBodyIndices(g.scene.r2.model))

    def sample() -> TrialSample:
        X = body.EvalPoseInWorld(pc)
        results = plant.get_contact_results_output_port().Eval(pc)
        touching, force = robot_contact(plant, inspector, results, body.index(), robot)
        return TrialSample(
            ctx.get_time(),
            ctrl.mode(cc),
            ctrl.stage(cc),
            X.translation(),
            X.rotation().matrix(),
            touching,
            force,
        )

    log.samples.append(sample())
    while ctx.get_time() < config.max_time:
        sim.AdvanceTo(ctx.get_time() + SAMPLE_PERIOD)
        log.samples.append(sample())
        if log.samples[-1].mode in (Mode.DONE, Mode.FAILED):
            break
        if _off_table(log.samples[-1].p_WO, g.scene.table_top_z):
            log.off_table = True
            break
    log.sim_time = ctx.get_time()
    log.p_WO_end = body.EvalPoseInWorld(pc).translation()
    log.held = log.samples[-1].touches_hand
    log.mode_end, log.status = ctrl.mode(cc), ctrl.status(cc)
    log.targets = {
        "hand_frame": targets.p_WH.tolist(),
        "thumb_tip": targets.p_WT.tolist(),
        "index_tip": targets.p_WI.tolist(),
    }
    if g.meshcat is not None and config.html:
        log.html = str(save_recording(g.meshcat, Path(config.html)))
    log.wall_time = time.perf_counter() - t_start
    return log


def run_trial(
    config: TrialConfig,
    model: GraspModel | None = None,
    backbone: Backbone | None = None,
    meshcat: Meshcat | None = None,
) -> TrialResult:
    """Simulates one trial (``simulate_trial``) and judges it (``judge``); never raises for
    a failed grasp (see ``reason``)."""
    return judge(simulate_trial(config, model, backbone, meshcat), config)
