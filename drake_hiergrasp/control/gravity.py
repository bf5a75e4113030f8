"""Gravity feed-forward for R2's PD-controlled actuators."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointActuatorIndex
from pydrake.systems.framework import BasicVector, LeafSystem


class GravityCompensation(LeafSystem):
    """Feed-forward actuation u = -Bᵀ τ_g(q) that cancels gravity on the actuated joints.

    Drake adds the plant's ``actuation`` input to its PD controllers' output, so with this
    system connected the PD gains only have to correct errors ("PD + gravity").

    Input ports: ``state`` (the plant's full state). Output ports: ``actuation``
    (``plant.num_actuators()``, actuator index order).
    """

    def __init__(self, plant: MultibodyPlant):
        super().__init__()
        self._plant = plant
        self._context = plant.CreateDefaultContext()
        self._nq = plant.num_positions()
        self._v_index = np.array(
            [
                plant.get_joint_actuator(JointActuatorIndex(i)).joint().velocity_start()
                for i in range(plant.num_actuators())
            ],
            dtype=int,
        )
        self._state = self.DeclareVectorInputPort("state", plant.num_multibody_states())
        self.DeclareVectorOutputPort(
            "actuation", BasicVector(plant.num_actuators()), self._calc_actuation
        )

    def _calc_actuation(self, context, output):
        x = self._state.Eval(context)
        self._plant.SetPositions(self._context, x[: self._nq])
        tau_g = self._plant.CalcGravityGeneralizedForces(self._context)
        output.SetFromVector(-tau_g[self._v_index])
