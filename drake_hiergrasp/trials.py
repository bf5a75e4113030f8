"""Simulated grasp trials: the whole diagram, one object, perceive → pre-shape → close → lift.

``build_grasp_diagram`` reads like the method's data flow (paper Section IV): the grasp station
(R2, table, object, head camera, gravity feed-forward, optionally meshcat:
``drake_hiergrasp.station``), the grasp-point generator named by ``TrialConfig.method``
(``drake_hiergrasp.grasping``: hier-feat, point-cloud, oracle or one a user registered) and
the sequenced controller, connected by port name only. ``run_trial`` simulates it
(``simulate_trial``, which logs the object's pose, the controller's mode and the contacts:
a ``TrialLog``), then judges the log (``judge``, pure: success and the reason).

Physics (``Scenario.plant_config``): a discrete MultibodyPlant with the SAP solver (needed by
the hand's coupler constraints), 5 ms steps in trials (``TrialConfig.time_step``; scenes
default to 2 ms), hydroelastic contact with a point-contact fallback; fingers and palm
compliant at 1e6 Pa, in trials only the thumb's and the index's last two phalanges, the other
links by point contact (``TrialConfig.hand_contact``), objects 5e6 Pa, the table rigid; object masses 0.15-0.40 kg and
friction 0.8-0.9 (``models/objects/novel.yaml``), table 0.8; phalanges 20 g; PD actuators
integrated implicitly by the plant.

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
from pydrake.geometry import Meshcat
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder, System

from drake_hiergrasp.control.grasp_controller import (
    ControllerConfig,
    GraspTargets,
    Mode,
    SequencedGraspController,
    controller_for,
)
from drake_hiergrasp.features.model import GraspModel
from drake_hiergrasp.features.model_io import ModelFileError, load_model
from drake_hiergrasp.grasping import GRASP_TARGETS, GeneratorInputs, make_grasp_generator
from drake_hiergrasp.grasping import demonstration_targets as demonstration_targets  # callers
from drake_hiergrasp.judging import (  # TrialResult and judge: callers import them here too
    SAMPLE_PERIOD,
    TrialLog,
    TrialResult,
    TrialSample,
    judge,
)
from drake_hiergrasp.perception.backbones import Backbone
from drake_hiergrasp.robot.r2 import HAND_CONTACTS
from drake_hiergrasp.scene.build import Scene
from drake_hiergrasp.scene.build import placed_object as placed_object  # callers import it here
from drake_hiergrasp.scene.contacts import robot_contact
from drake_hiergrasp.scene.objects import ObjectSpec, SceneError, load_object_set
from drake_hiergrasp.scene.scenario import CONTACT_MODELS, PlacedObject, Scenario, load_scenario
from drake_hiergrasp.station import GraspStation, connect_by_name, make_grasp_station
from drake_hiergrasp.visualization import draw_targets, save_recording

TRIAL_METHODS = ("hier-feat", "point-cloud")
"""The methods of the paper's Table III ('oracle' and any registered generator also run:
``drake_hiergrasp.grasping.grasp_generator_names``)."""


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
    """The grasp-point generator, by its registered name: 'hier-feat', 'point-cloud',
    'oracle' or one added with ``register_grasp_generator`` (only it changes)."""
    scenario: str = "default"
    hand_from_tips: float = 0.0
    """hier-feat: how much the hand target follows the predicted tips rather than its own
    features (``drake_hiergrasp.systems.targets_with_posture``). 0, the default, is the
    design's: the arm goes to the conv-4 features' hand-frame vote (anchored to the
    object's extent like the tips, ``features.anchoring``); 1 places the hand from the
    predicted tips. With the anchoring both lifted 49 of 50 and 29 of 30 on the development
    poses (seeds 3131 and 4242); without it the conv-4 target lifted 37 and 23."""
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
    """The plant's time step for trials (s); None keeps the scenario's (2 ms). The grasps
    hold at both; 5 ms runs faster (``benchmarks/bench_trial.py`` compares them)."""
    contact_model: str | None = None
    """The plant's contact model for trials: 'point', 'hydroelastic' or
    'hydroelastic_with_fallback'; None keeps the scenario's (hydroelastic with a point
    fallback)."""
    hand_contact: str | None = "pinch"
    """How R2's hand touches (``R2Config.hand_contact``): 'pinch' (the default) keeps the
    thumb's and the index's last two phalanges hydroelastic and lets the other links touch
    by point contact; 'hydroelastic' the whole hand (the R2 model's own, None keeps the
    scenario's); 'point' none of it. On the 100 development trials (pose seed 3131)
    'pinch' gave the same outcomes as 'hydroelastic' at about 1.2 times its speed, and
    'point' about 1.6 times its speed with 4 of the point-cloud baseline's grasps lost
    (``benchmarks/bench_trial.py`` compares them one trial at a time)."""
    oracle_targets: GraspTargets | None = None
    """For ``method="oracle"``: given targets (e.g. a demonstration's) take the grasp-point
    generator's place, to measure the controller and physics alone."""


def trial_scenario(config: TrialConfig) -> Scenario:
    """The scenario of a trial: ``config.scenario`` with the one object at its pose and the
    trial's plant time step, contact model and hand contact."""
    base = load_scenario(config.scenario)
    pose = config.pose or PlacedObject(name=config.object_name)
    pose = dataclasses.replace(pose, name=config.object_name)
    scenario = dataclasses.replace(base, object_set=config.object_set, objects=[pose])
    scenario.plant_config = copy.deepcopy(scenario.plant_config)
    if config.time_step is not None:
        scenario.plant_config.time_step = config.time_step
    for name, choices in (("contact_model", CONTACT_MODELS), ("hand_contact", HAND_CONTACTS)):
        value = getattr(config, name)
        if value is not None and value not in choices:
            raise ValueError(
                f"TrialConfig.{name} is {value!r}; use one of {choices} (or None for the "
                "scenario's)"
            )
    if config.contact_model is not None:
        scenario.plant_config.contact_model = config.contact_model
    if config.hand_contact is not None:
        scenario.r2 = dataclasses.replace(scenario.r2, hand_contact=config.hand_contact)
    return scenario


@dataclass
class GraspDiagram:
    """The built diagram and handles to its parts."""

    diagram: Diagram
    station: GraspStation
    controller: SequencedGraspController
    generator: System
    """The grasp-point generator (output ``grasp_targets``; hier-feat also ``features``)."""
    meshcat: Meshcat | None
    spec: ObjectSpec

    @property
    def scene(self) -> Scene:
        """The station's scene: plant, scene graph, R2, the objects' bodies."""
        return self.station.scene


def build_grasp_diagram(
    config: TrialConfig,
    model: GraspModel | None = None,
    backbone: Backbone | None = None,
    meshcat: Meshcat | None = None,
) -> GraspDiagram:
    """Station → grasp-point generator (``config.method``) → sequenced controller → station,
    connected by port name.

    ``model`` (else loaded from ``config.model_path``) and ``backbone`` (else made from the
    model's) are loaded only if the generator needs them. Raises ``ValueError`` for an
    unknown method (naming the registered ones), ``SceneError`` and ``ModelFileError``."""
    scenario = trial_scenario(config)
    if config.meshcat or config.html:
        meshcat = meshcat or Meshcat()
        station_meshcat = meshcat
    else:
        station_meshcat = None
    b = DiagramBuilder()
    station = b.AddSystem(make_grasp_station(scenario, station_meshcat))
    spec = station.scene.object_specs[config.object_name]

    inputs = GeneratorInputs(station, config, model, backbone)
    generator = b.AddSystem(make_grasp_generator(config.method, inputs))
    connect_by_name(b, station, generator)

    q0 = np.array([*scenario.r2.arm_initial, *scenario.r2.hand_initial])
    controller = b.AddSystem(
        SequencedGraspController(
            station.plant,
            station.scene.r2.model,
            config.controller or controller_for(spec.grasp_type),
            q0,
            station.scene_graph.model_inspector(),
        )
    )
    controller.set_name("sequenced_grasp_controller")
    b.Connect(generator.GetOutputPort(GRASP_TARGETS), controller.GetInputPort("targets"))
    connect_by_name(b, station, controller, [f"{station.robot}.state", "contact_results"])
    b.Connect(
        controller.GetOutputPort("desired_state"),
        station.GetInputPort(f"{station.robot}.desired_state"),
    )
    diagram = b.Build()
    diagram.set_name("grasp_trial")
    return GraspDiagram(diagram, station, controller, generator, meshcat, spec)


def _off_table(p_WO: np.ndarray, table_top_z: float) -> bool:
    """Pushed off the table: the trial stops before the object falls for ever (or, caught
    on the table's edge under stiff contact, the simulation diverges)."""
    return p_WO[2] < table_top_z - 0.02 or not np.all(np.isfinite(p_WO))


def drake_failure(e: BaseException) -> bool:
    """Whether ``e`` is Drake failing as pydrake raises it (any ``RuntimeError``, or a
    ``SystemExit`` whose text starts "Failure at ...", a failed check), not an exit asked
    for by the program or the user."""
    if isinstance(e, RuntimeError):
        return True
    return isinstance(e, SystemExit) and str(e).lstrip().startswith("Failure at")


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
        if model is None and config.model_path:
            model = load_model(config.model_path)
        spec = load_object_set(config.object_set)[config.object_name]
        if model is not None and spec.grasp_type != model.object_type:
            log.setup_error = (
                f"wrong model: it was trained on {model.object_type}s and "
                f"'{spec.name}' is a {spec.grasp_type}"
            )
            return log
        g = build_grasp_diagram(config, model, backbone, meshcat)
    except (ModelFileError, SceneError, KeyError, ValueError) as e:
        log.setup_error = f"cannot set up the trial: {e}"
        return log
    station, ctrl = g.station, g.controller
    sim = Simulator(g.diagram)
    ctx = sim.get_mutable_context()
    sc = station.GetMyContextFromRoot(ctx)
    cc = ctrl.GetMyContextFromRoot(ctx)
    poses = station.GetOutputPort("body_poses")
    contacts = station.GetOutputPort("contact_results")
    body = int(g.scene.object_bodies[config.object_name].index())
    X0 = poses.Eval(sc)[body]
    log.p_WO_start, log.R_WO_start = X0.translation(), X0.rotation().matrix()
    if g.meshcat is not None and config.html:
        g.meshcat.StartRecording(set_visualizations_while_recording=False)
    t0 = time.perf_counter()
    sim.Initialize()  # the controller pulls the targets: render, perceive, trace, vote
    log.perception_time = time.perf_counter() - t0
    targets = ctrl.targets(cc)
    if g.meshcat is not None and targets.ok:
        feats = None
        if g.generator.HasOutputPort("features"):
            feats = g.generator.GetOutputPort("features").Eval(
                g.generator.GetMyContextFromRoot(ctx)
            )
        draw_targets(g.meshcat, targets, feats)

    plant, inspector = station.plant, station.scene_graph.model_inspector()
    robot = set(plant.GetBodyIndices(g.scene.r2.model))

    def sample() -> TrialSample:
        X = poses.Eval(sc)[body]
        touching, force = robot_contact(plant, inspector, contacts.Eval(sc), body, robot)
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
        try:
            sim.AdvanceTo(ctx.get_time() + SAMPLE_PERIOD)
        except (RuntimeError, SystemExit) as e:
            # A contact step that diverged: Drake refuses the non-finite state (pydrake
            # raises its assertion failures as SystemExit). The trial has failed; the
            # run goes on. Any other exit (Ctrl-C's, sys.exit) is not a trial's to keep.
            if isinstance(e, SystemExit) and not drake_failure(e):
                raise
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            log.sim_error = (
                f"simulation failed: Drake stopped at {ctx.get_time():.2f} s in the "
                f"{ctrl.mode(cc).name.lower()} phase ({first.split(' in ')[-1]})"
            )
            log.sim_time = ctx.get_time()
            log.targets = _target_lists(targets)
            log.wall_time = time.perf_counter() - t_start
            return log
        log.samples.append(sample())
        if log.samples[-1].mode in (Mode.DONE, Mode.FAILED):
            break
        if _off_table(log.samples[-1].p_WO, g.scene.table_top_z):
            log.off_table = True
            break
    log.sim_time = ctx.get_time()
    log.p_WO_end = poses.Eval(sc)[body].translation()
    log.held = log.samples[-1].touches_hand
    log.mode_end, log.status = ctrl.mode(cc), ctrl.status(cc)
    log.targets = _target_lists(targets)
    if g.meshcat is not None and config.html:
        log.html = str(save_recording(g.meshcat, Path(config.html)))
    log.wall_time = time.perf_counter() - t_start
    return log


def _target_lists(targets: GraspTargets) -> dict[str, list[float]]:
    return {
        "hand_frame": targets.p_WH.tolist(),
        "thumb_tip": targets.p_WT.tolist(),
        "index_tip": targets.p_WI.tolist(),
    }


def run_trial(
    config: TrialConfig,
    model: GraspModel | None = None,
    backbone: Backbone | None = None,
    meshcat: Meshcat | None = None,
) -> TrialResult:
    """Simulates one trial (``simulate_trial``) and judges it (``judge``); never raises for
    a failed grasp (see ``reason``)."""
    return judge(simulate_trial(config, model, backbone, meshcat), config)
