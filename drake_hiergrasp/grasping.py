"""Grasp-point generators by name: the part of the trial diagram that turns the head camera's
view into ``GraspTargets`` for the sequenced controller.

A generator is a Drake system (usually a small Diagram) whose input ports are named like the
station outputs it reads (``head_camera.color_image``, ...; see
``drake_hiergrasp.station``) and whose one output port ``grasp_targets`` carries
``GraspTargets``; it may also output ``features`` (``LocatedFeatures``, drawn in meshcat).
``build_grasp_diagram`` connects it to the station by port name only.

Built in: ``hier-feat`` (the paper's method, Section IV: masked CNN → hierarchical features →
grasp points), ``point-cloud`` (the paper's baseline, Section V: the hand centred on the
object's point cloud) and ``oracle`` (given targets, e.g. a demonstration's, to measure the
controller and physics alone). ``register_grasp_generator`` adds one::

    def constant(inputs: GeneratorInputs) -> System:
        return constant_targets(my_targets)

    register_grasp_generator("constant", constant)
    run_trial(TrialConfig(method="constant", ...))
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Diagram, DiagramBuilder, System
from pydrake.systems.primitives import ConstantValueSource

from drake_hiergrasp.control.sequencer import GraspTargets
from drake_hiergrasp.features.model_io import ModelFileError, load_model
from drake_hiergrasp.perception.backbones import make_backbone
from drake_hiergrasp.robot.kinematics import hand_tips_in_hand_frame
from drake_hiergrasp.robot.r2 import HAND_FRAME
from drake_hiergrasp.systems import (
    GraspPointGenerator,
    HierarchicalFeatureLocator,
    MaskedCnnPerceiver,
    PointCloudGraspGenerator,
)

if TYPE_CHECKING:
    from drake_hiergrasp.features.model import GraspModel
    from drake_hiergrasp.perception.backbones import Backbone
    from drake_hiergrasp.station import GraspStation
    from drake_hiergrasp.trials import TrialConfig

GRASP_TARGETS = "grasp_targets"
"""The name of every generator's output port."""

PERCEIVER_INPUTS = ("color_image", "depth_image_32f", "camera_pose", "camera_info")
"""The head camera's ports the masked CNN perceiver reads."""


@dataclass
class GeneratorInputs:
    """What a generator factory may use. ``model`` and ``backbone`` are loaded on first use
    (a generator that needs neither never loads them)."""

    station: GraspStation
    """The built station (its ``plant`` for kinematics, ``camera_port`` for port names)."""
    config: TrialConfig
    """The trial's configuration."""
    _model: GraspModel | None = None
    _backbone: Backbone | None = None

    @property
    def model(self) -> GraspModel:
        """The trial's trained model (given, or loaded from ``config.model_path``)."""
        if self._model is None:
            if not self.config.model_path:
                raise ModelFileError(
                    f"method '{self.config.method}' needs a trained model: give one, or "
                    "TrialConfig.model_path ('hiergrasp train' makes one)"
                )
            self._model = load_model(self.config.model_path)
        return self._model

    @property
    def backbone(self) -> Backbone:
        """The CNN the model was trained with (given, or made from the model's name)."""
        if self._backbone is None:
            m = self.model
            self._backbone = make_backbone(m.backbone, roles=tuple(m.roles))
        return self._backbone


GeneratorFactory = Callable[[GeneratorInputs], System]
"""Makes a generator's system (named input ports, output ``grasp_targets``)."""

_GENERATORS: dict[str, GeneratorFactory] = {}


def register_grasp_generator(name: str, factory: GeneratorFactory, replace: bool = False) -> None:
    """Makes ``factory`` available as ``TrialConfig.method = name``.

    Raises ``ValueError`` when ``name`` is taken (unless ``replace``)."""
    if not name or not isinstance(name, str):
        raise ValueError(f"a grasp generator needs a non-empty name, got {name!r}")
    if name in _GENERATORS and not replace:
        raise ValueError(
            f"a grasp generator '{name}' is already registered; pass replace=True to replace it"
        )
    _GENERATORS[name] = factory


def grasp_generator_names() -> tuple[str, ...]:
    """The registered generators' names, built-ins first."""
    return tuple(_GENERATORS)


def make_grasp_generator(name: str, inputs: GeneratorInputs) -> System:
    """The system of the generator registered as ``name``, checked to output
    ``grasp_targets``.

    Raises ``ValueError`` for an unknown name (listing the registered ones) or a system
    without a ``grasp_targets`` output."""
    if name not in _GENERATORS:
        raise ValueError(
            f"unknown trial method '{name}'; choose from {grasp_generator_names()} "
            "(or add one with drake_hiergrasp.grasping.register_grasp_generator)"
        )
    system = _GENERATORS[name](inputs)
    if not system.HasOutputPort(GRASP_TARGETS):
        raise ValueError(
            f"grasp generator '{name}' made a system without a '{GRASP_TARGETS}' output port"
        )
    return system


def _add_perceiver(builder: DiagramBuilder, inputs: GeneratorInputs) -> MaskedCnnPerceiver:
    """The masked CNN perceiver, its inputs exported under the station's camera port names."""
    perceiver = builder.AddSystem(MaskedCnnPerceiver(inputs.backbone, inputs.model.perception))
    perceiver.set_name("masked_cnn_perceiver")
    for name in PERCEIVER_INPUTS:
        builder.ExportInput(perceiver.GetInputPort(name), inputs.station.camera_port(name))
    return perceiver


def hier_feat_generator(inputs: GeneratorInputs) -> Diagram:
    """The paper's method (Section IV): masked CNN perceiver → hierarchical-feature locator
    → grasp-point generator. Outputs ``grasp_targets`` and ``features``."""
    model, b = inputs.model, DiagramBuilder()
    perceiver = _add_perceiver(b, inputs)
    locator = b.AddSystem(HierarchicalFeatureLocator(model, inputs.backbone))
    locator.set_name("hierarchical_feature_locator")
    points = b.AddSystem(GraspPointGenerator(model, inputs.config.hand_from_tips))
    points.set_name("grasp_point_generator")
    b.Connect(perceiver.GetOutputPort("perception"), locator.GetInputPort("perception"))
    b.Connect(locator.GetOutputPort("features"), points.GetInputPort("features"))
    b.ExportOutput(points.GetOutputPort("targets"), GRASP_TARGETS)
    b.ExportOutput(locator.GetOutputPort("features"), "features")
    diagram = b.Build()
    diagram.set_name("hier_feat_generator")
    return diagram


def point_cloud_generator(inputs: GeneratorInputs) -> Diagram:
    """The paper's point-cloud baseline (Section V): masked CNN perceiver → the hand
    centred on the object's points, turned and pre-shaped as the model's demonstrations."""
    model, b = inputs.model, DiagramBuilder()
    if model.posture is None:
        raise ModelFileError("the model carries no hand posture; retrain it")
    station = inputs.station
    tips = hand_tips_in_hand_frame(station.plant, station.scene.r2.model, model.posture.q_hand)
    perceiver = _add_perceiver(b, inputs)
    cloud = b.AddSystem(PointCloudGraspGenerator(model, tips))
    cloud.set_name("point_cloud_grasp_generator")
    b.Connect(perceiver.GetOutputPort("perception"), cloud.GetInputPort("perception"))
    b.ExportOutput(cloud.GetOutputPort("targets"), GRASP_TARGETS)
    diagram = b.Build()
    diagram.set_name("point_cloud_generator")
    return diagram


def constant_targets(targets: GraspTargets, name: str = "constant_targets") -> Diagram:
    """A generator that always outputs ``targets`` (no inputs)."""
    b = DiagramBuilder()
    source = b.AddSystem(ConstantValueSource(AbstractValue.Make(targets)))
    source.set_name("targets")
    b.ExportOutput(source.get_output_port(), GRASP_TARGETS)
    diagram = b.Build()
    diagram.set_name(name)
    return diagram


def oracle_generator(inputs: GeneratorInputs) -> Diagram:
    """``config.oracle_targets`` (e.g. ``demonstration_targets``) in the generator's place."""
    if inputs.config.oracle_targets is None:
        raise ValueError(
            "method 'oracle' needs TrialConfig.oracle_targets (e.g. demonstration_targets)"
        )
    return constant_targets(inputs.config.oracle_targets, "oracle_targets")


def demonstration_targets(record, model: GraspModel) -> GraspTargets:
    """A dataset record's demonstrated hand frame, tips and hand orientation as targets,
    pre-shaped as the model's posture (what the 'oracle' generator is given)."""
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


register_grasp_generator("hier-feat", hier_feat_generator)
register_grasp_generator("point-cloud", point_cloud_generator)
register_grasp_generator("oracle", oracle_generator)
