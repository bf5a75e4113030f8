"""The sequenced grasp controller as a Drake LeafSystem: a thin adapter of ``GraspSequencer``.

The control law (arm φ|conv-4 → hand φ|conv-3 → close → lift, paper Section IV-C) lives in
``drake_hiergrasp.control.sequencer`` as plain Python; its gains and thresholds in
``drake_hiergrasp.control.config`` (per grasp type, ``models/controllers/*.yaml``). This
system holds the sequencer's whole state (``SequencerState``) in one abstract state,
evaluates R2's kinematics with Drake (``drake_hiergrasp.robot.kinematics``) and the contact
force from the plant's contact results (``drake_hiergrasp.scene.contacts``), and answers
queries about it (``mode``, ``stage``, ``status``, ``targets``) so that nothing outside
reads its state directly.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from drake_hiergrasp.control.config import ControllerConfig, controller_for
from drake_hiergrasp.control.sequencer import (
    FLEXION,
    HAND_TASK_JOINTS,
    OPEN_HAND,
    WRIST_JOINTS,
    GraspSequencer,
    GraspTargets,
    Mode,
    SequencerState,
)
from drake_hiergrasp.control.sequencer import approach_direction as _approach_direction
from drake_hiergrasp.robot.kinematics import R2Kinematics, rotation_error
from drake_hiergrasp.robot.r2 import PALM_CENTER_H, actuator_joint_names
from drake_hiergrasp.scene.contacts import contact_force_between

__all__ = [
    "FLEXION",
    "HAND_TASK_JOINTS",
    "OPEN_HAND",
    "WRIST_JOINTS",
    "ControllerConfig",
    "GraspTargets",
    "Mode",
    "SequencedGraspController",
    "approach_direction",
    "controller_for",
    "rotation_error",
]


def approach_direction(targets: GraspTargets) -> np.ndarray:
    """R2's approach direction for ``targets`` (``sequencer.approach_direction`` with R2's
    palm centre)."""
    return _approach_direction(targets, PALM_CENTER_H)


class SequencedGraspController(LeafSystem):
    """Arm → hand → close → lift, as desired joint positions for R2's PD actuators.

    Input ports:
      - ``targets`` (AbstractValue ``GraspTargets``): read once, when the trial starts
        (perception upstream runs only then), and again when ``replan`` is called.
      - ``r2.state``: R2's model-instance state (the station's ``r2.state``).
      - ``contact_results`` (only with ``inspector``): the plant's contact results.
    Output ports:
      - ``desired_state``: [q_d; 0] for the R2 model instance's actuators (actuator order).
      - ``mode``: the phase, a ``Mode`` value (1-vector).
      - ``phi``: the current phase's potential (1-vector, m²).
    State: one abstract ``SequencerState``, stepped by ``GraspSequencer`` every
    ``config.period``.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        model,
        config: ControllerConfig | None = None,
        q_initial: np.ndarray | None = None,
        inspector=None,
    ):
        """``inspector`` (the SceneGraph's model inspector) enables the ``contact_results``
        input, and with it the contact-force hand-overs (``arm.contact_stop_force``,
        ``hand.contact_force``)."""
        super().__init__()
        self.cfg = config or ControllerConfig()
        self.kin = R2Kinematics(plant, model)
        self.sequencer = GraspSequencer(self.cfg, self.kin, PALM_CENTER_H)
        self._plant = plant
        act = actuator_joint_names(plant)
        self._act_order = np.array([self.kin.names.index(n) for n in act])
        self._state = self.DeclareAbstractState(
            AbstractValue.Make(self.sequencer.initial_state(q_initial))
        )
        self._targets_port = self.DeclareAbstractInputPort(
            "targets", AbstractValue.Make(GraspTargets.none("not connected"))
        )
        # Where each actuated joint's position lies in R2's own state vector.
        in_model = plant.GetPositionsFromArray(model, np.arange(plant.num_positions(), dtype=float))
        local = {int(g): i for i, g in enumerate(in_model)}
        self._q_local = np.array([local[int(g)] for g in self.kin.q_index])
        self._state_port = self.DeclareVectorInputPort(
            f"{plant.GetModelInstanceName(model)}.state", plant.num_multibody_states(model)
        )
        # The outputs read only the sequencer's state: cached until an update changes it.
        on_state = {self.abstract_state_ticket(self._state)}
        self.DeclareVectorOutputPort(
            "desired_state",
            BasicVector(2 * len(act)),
            self._calc_desired,
            prerequisites_of_calc=on_state,
        )
        self.DeclareVectorOutputPort(
            "mode", BasicVector(1), self._calc_mode, prerequisites_of_calc=on_state
        )
        self.DeclareVectorOutputPort(
            "phi", BasicVector(1), self._calc_phi, prerequisites_of_calc=on_state
        )
        self._inspector = inspector
        self._robot_bodies = set(plant.GetBodyIndices(model))
        self._contact_port = None
        if inspector is not None:
            from pydrake.multibody.plant import ContactResults

            self._contact_port = self.DeclareAbstractInputPort(
                "contact_results", AbstractValue.Make(ContactResults())
            )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.cfg.period, 0.0, self._update)

    # -- ports ------------------------------------------------------------------------
    def targets_input_port(self):
        """The ``targets`` input port."""
        return self._targets_port

    def state_input_port(self):
        """The ``r2.state`` input port (R2's model-instance state)."""
        return self._state_port

    def _calc_desired(self, context, output):
        q_d = self._sequencer_state(context).q_d
        output.SetFromVector(np.concatenate([q_d[self._act_order], np.zeros(19)]))

    def _calc_mode(self, context, output):
        output.SetFromVector([float(self._sequencer_state(context).mode)])

    def _calc_phi(self, context, output):
        output.SetFromVector([self._sequencer_state(context).phi])

    # -- queries for trial code -------------------------------------------------------
    def _sequencer_state(self, context) -> SequencerState:
        return context.get_abstract_state(self._state).get_value()

    def mode(self, context) -> Mode:
        """The current phase."""
        return self._sequencer_state(context).mode

    def stage(self, context) -> int:
        """The arm phase's way point (0 above, 1 pre-grasp, 2 target; see
        ``SequencerState.stage``)."""
        return self._sequencer_state(context).stage

    def status(self, context) -> str:
        """Why the controller failed (empty while it has not)."""
        return self._sequencer_state(context).status

    def targets(self, context) -> GraspTargets:
        """The targets latched at the start of the trial."""
        return self._sequencer_state(context).targets

    def replan(self, context) -> None:
        """Perceive again (reads ``targets`` now) and restart from the arm phase."""
        self._latch(context, context.get_mutable_state())

    def unreachable(self, targets: GraspTargets) -> str:
        """Why ``targets`` cannot be reached (empty when they may be)."""
        return self.sequencer.unreachable(targets)

    def contact_force(self, context) -> float:
        """Total contact force (N) between R2 and anything but R2 and the world (table)."""
        if self._contact_port is None or not self._contact_port.HasValue(context):
            return 0.0
        return contact_force_between(
            self._plant,
            self._inspector,
            self._contact_port.Eval(context),
            self._robot_bodies,
        )

    # -- events -----------------------------------------------------------------------
    def _measured(self, context) -> np.ndarray:
        x = self._state_port.Eval(context)
        return x[self._q_local]

    def _latch(self, context, state) -> None:
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        targets = self._targets_port.Eval(context)
        self.sequencer.start(s, targets, context.get_time(), self._measured(context))

    def _initialize(self, context, state):
        self._latch(context, state)
        return EventStatus.Succeeded()

    def _update(self, context, state):
        s = state.get_mutable_abstract_state(self._state).get_mutable_value()
        if s.mode in (Mode.DONE, Mode.FAILED, Mode.WAIT):
            return EventStatus.Succeeded()
        self.sequencer.step(
            s, context.get_time(), self._measured(context), lambda: self.contact_force(context)
        )
        return EventStatus.Succeeded()
