"""Simulated grasp trials: the whole diagram, one object, perceive → pre-shape → close → lift.

``build_grasp_diagram`` reads like the data flow of ``../shared/DESIGN.md``: the scene
(R2, table, object), the head camera, the masked CNN perceiver, the hierarchical-feature
locator and the grasp-point generator (or, for ``method="point-cloud"``, the point-cloud
generator in their place, nothing else changed), the sequenced controller, gravity
feed-forward, and optionally meshcat. ``run_trial`` simulates it and judges the outcome.

Physics (``Scenario.plant_config``): a discrete MultibodyPlant with the SAP solver (needed by
the hand's coupler constraints), 5 ms steps in trials (``TrialConfig.time_step``; scenes
default to 2 ms), hydroelastic contact with a point-contact fallback; fingers and palm compliant at 1e6 Pa, objects 5e6 Pa, the table rigid; object
masses 0.15-0.40 kg and friction 0.8-0.9 (``models/objects/novel.yaml``), table 0.8;
phalanges 20 g; PD actuators integrated implicitly by the plant (DESIGN.md, "Measured").

Success (paper Section V, made measurable): the object ends at least ``lift_success`` (10
cm) above where it started and still touches the hand ``hold_time`` (2 s) after the lift.
Failure reasons: no features / perception failed, unreachable target, controller did not
converge, knocked over, object slipped, wrong model.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform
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
from drake_hiergrasp.features.learning import GraspModel
from drake_hiergrasp.features.model_io import ModelFileError, load_model
from drake_hiergrasp.perception.backbones import Backbone, make_backbone
from drake_hiergrasp.robot.r2 import (
    HAND_FRAME,
    HAND_JOINTS,
    INDEX_TIP,
    THUMB_TIP,
)
from drake_hiergrasp.scene.build import _UPRIGHT_ROTATIONS, build_scene
from drake_hiergrasp.scene.objects import ObjectSpec, SceneError, load_object_set
from drake_hiergrasp.scene.scenario import PlacedObject, Scenario, load_scenario
from drake_hiergrasp.sensing.rgbd import add_rgbd_sensor
from drake_hiergrasp.systems import (
    GraspPointGenerator,
    HierarchicalFeatureLocator,
    LocatedFeatures,
    MaskedCnnPerceiver,
    PointCloudGraspGenerator,
)
from drake_hiergrasp.visualization import add_meshcat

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


@dataclass
class TrialResult:
    object_name: str
    method: str
    success: bool
    reason: str
    """Empty on success; otherwise why the trial failed."""
    lift: float = float("nan")
    """How far the object rose (m)."""
    sim_time: float = 0.0
    wall_time: float = 0.0
    perception_time: float = 0.0
    """Wall time of perception and grasp points at the start (s)."""
    modes: list[tuple[float, str]] = field(default_factory=list)
    """(time, mode) at each change of the controller's mode."""
    targets: dict[str, list[float]] = field(default_factory=dict)
    html: str = ""

    @property
    def realtime_factor(self) -> float:
        """Simulated time per wall-clock second, perception excluded."""
        dt = self.wall_time - self.perception_time
        return self.sim_time / dt if dt > 0 else float("nan")

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["realtime_factor"] = self.realtime_factor
        return d


def placed_object(spec: ObjectSpec, X_WO: RigidTransform) -> PlacedObject:
    """The ``PlacedObject`` (xy, yaw, upright) of a resting pose X_WO."""
    R = X_WO.rotation().matrix()
    best = max(_UPRIGHT_ROTATIONS, key=lambda u: (R @ _UPRIGHT_ROTATIONS[u].matrix().T)[2, 2])
    Rz = R @ _UPRIGHT_ROTATIONS[best].matrix().T
    yaw = float(np.degrees(np.arctan2(Rz[1, 0], Rz[0, 0])))
    return PlacedObject(
        name=spec.name, xy=[float(v) for v in X_WO.translation()[:2]], yaw_deg=yaw, upright=best
    )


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


def hand_tips_in_hand_frame(plant, model_instance, q_hand) -> dict[str, np.ndarray]:
    """Thumb ('T') and index ('I') tip positions in the hand frame H for hand joints q."""
    ctx = plant.CreateDefaultContext()
    from drake_hiergrasp.robot.r2 import COUPLED_JOINTS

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


EFFECTOR_COLORS = {
    "hand_frame": Rgba(0.1, 0.4, 1.0, 0.9),
    "thumb_tip": Rgba(1.0, 0.2, 0.1, 0.9),
    "index_tip": Rgba(0.1, 0.8, 0.2, 0.9),
}


def draw_targets(meshcat: Meshcat, targets: GraspTargets, features: LocatedFeatures | None):
    """Targets as spheres (hand frame blue, thumb red, index green) and, smaller and
    paler, the located features of each end effector."""
    for name, p in (
        ("hand_frame", targets.p_WH),
        ("thumb_tip", targets.p_WT),
        ("index_tip", targets.p_WI),
    ):
        meshcat.SetObject(f"targets/{name}", Sphere(0.012), EFFECTOR_COLORS[name])
        meshcat.SetTransform(f"targets/{name}", RigidTransform(p))
    if features is None or features.error:
        return
    for e, pts in features.positions_W().items():
        c = EFFECTOR_COLORS[e]
        pale = Rgba(c.r(), c.g(), c.b(), 0.45)
        for i, p in enumerate(pts):
            meshcat.SetObject(f"features/{e}/{i}", Sphere(0.006), pale)
            meshcat.SetTransform(f"features/{e}/{i}", RigidTransform(p))


def run_trial(
    config: TrialConfig,
    model: GraspModel | None = None,
    backbone: Backbone | None = None,
    meshcat: Meshcat | None = None,
) -> TrialResult:
    """Builds and simulates one trial; never raises for a failed grasp (see ``reason``)."""
    t_start = time.perf_counter()
    fail = functools.partial(TrialResult, config.object_name, config.method, False)
    try:
        if model is None:
            model = load_model(config.model_path)
        spec = load_object_set(config.object_set)[config.object_name]
        if spec.grasp_type != model.object_type:
            return fail(
                f"wrong model: it was trained on {model.object_type}s and "
                f"'{spec.name}' is a {spec.grasp_type}"
            )
        g = build_grasp_diagram(config, model, backbone, meshcat)
    except (ModelFileError, SceneError, KeyError, ValueError) as e:
        return fail(f"cannot set up the trial: {e}")
    plant, ctrl = g.scene.plant, g.controller
    sim = Simulator(g.diagram)
    ctx = sim.get_mutable_context()
    pc = plant.GetMyContextFromRoot(ctx)
    cc = ctrl.GetMyContextFromRoot(ctx)
    body = g.scene.object_bodies[config.object_name]
    X0 = body.EvalPoseInWorld(pc)
    if g.meshcat is not None and config.html:
        g.meshcat.StartRecording(set_visualizations_while_recording=False)
    t0 = time.perf_counter()
    sim.Initialize()  # the controller pulls the targets: render, perceive, trace, vote
    perception_time = time.perf_counter() - t0
    targets = ctrl.targets(cc)
    if g.meshcat is not None and targets.ok:
        feats = (
            g.locator.get_output_port(0).Eval(g.locator.GetMyContextFromRoot(ctx))
            if (g.locator is not None)
            else None
        )
        draw_targets(g.meshcat, targets, feats)
    modes = [(0.0, ctrl.mode(cc).name.lower())]
    reason = ""
    moved_before_close = tilt_before_close = 0.0
    disturbed = ""
    off_table = False
    while ctx.get_time() < config.max_time:
        sim.AdvanceTo(ctx.get_time() + 0.1)
        m = ctrl.mode(cc)
        if m.name.lower() != modes[-1][1]:
            modes.append((round(ctx.get_time(), 3), m.name.lower()))
        X = body.EvalPoseInWorld(pc)
        if m <= Mode.HAND:
            d = float(np.linalg.norm(X.translation() - X0.translation()))
            moved_before_close = max(moved_before_close, d)
            tilt_before_close = max(tilt_before_close, _angle_deg(X, X0))
            if (d > 0.01 or tilt_before_close > 5) and not disturbed:
                stage = ctrl.stage(cc)
                disturbed = f"{m.name.lower()} phase (stage {stage}) at {ctx.get_time():.1f} s"
        if m in (Mode.DONE, Mode.FAILED):
            break
        if X.translation()[2] < g.scene.table_top_z - 0.02 or not np.all(
            np.isfinite(X.translation())
        ):
            # Pushed off the table: stop before the object falls for ever (or, caught on
            # the table's edge under stiff contact, the simulation diverges).
            off_table = True
            break
    sim_time = ctx.get_time()
    X = body.EvalPoseInWorld(pc)
    lift = float(X.translation()[2] - X0.translation()[2])
    held = _touches_hand(g, pc, body)
    mode = ctrl.mode(cc)
    if off_table:
        reason = (
            f"knocked over: the object was pushed off the table in the {mode.name.lower()} "
            f"phase at {sim_time:.1f} s"
        )
    elif mode == Mode.FAILED:
        reason = ctrl.status(cc)
    elif mode != Mode.DONE:
        reason = f"timed out after {sim_time:.1f} s in the {mode.name.lower()} phase"
    elif lift >= config.lift_success and held:
        reason = ""
    elif lift < 0.01 and (tilt_before_close > 20 or moved_before_close > 0.03):
        reason = (
            f"knocked over: the object moved {moved_before_close * 100:.1f} cm and turned "
            f"{tilt_before_close:.0f} deg before the hand closed (first moved in the "
            f"{disturbed or 'approach'})"
        )
    else:
        reason = f"object slipped: it rose {lift * 100:.1f} cm" + (
            "" if held else " and is no longer in the hand"
        )
    html = ""
    if g.meshcat is not None and config.html:
        g.meshcat.StopRecording()
        g.meshcat.PublishRecording()
        Path(config.html).parent.mkdir(parents=True, exist_ok=True)
        Path(config.html).write_text(g.meshcat.StaticHtml())
        html = str(config.html)
    return TrialResult(
        config.object_name,
        config.method,
        success=not reason,
        reason=reason,
        lift=lift,
        sim_time=sim_time,
        wall_time=time.perf_counter() - t_start,
        perception_time=perception_time,
        modes=modes,
        targets={
            "hand_frame": targets.p_WH.tolist(),
            "thumb_tip": targets.p_WT.tolist(),
            "index_tip": targets.p_WI.tolist(),
        },
        html=html,
    )


def _angle_deg(X: RigidTransform, X0: RigidTransform) -> float:
    R = X.rotation().matrix() @ X0.rotation().matrix().T
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))


def _touches_hand(g: GraspDiagram, plant_context, body) -> bool:
    """Whether any R2 body is in contact with the object."""
    plant = g.scene.plant
    results = plant.get_contact_results_output_port().Eval(plant_context)
    robot = set(plant.GetBodyIndices(g.scene.r2.model))
    inspector = g.scene.scene_graph.model_inspector()
    pairs = []
    for k in range(results.num_hydroelastic_contacts()):
        s = results.hydroelastic_contact_info(k).contact_surface()
        pairs.append(
            tuple(
                plant.GetBodyFromFrameId(inspector.GetFrameId(i)).index()
                for i in (s.id_M(), s.id_N())
            )
        )
    for k in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(k)
        pairs.append((info.bodyA_index(), info.bodyB_index()))
    me = body.index()
    return any((a == me and b in robot) or (b == me and a in robot) for a, b in pairs)
