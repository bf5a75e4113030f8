"""Who touches whom in a plant's contact results: one reading for the controller and the judge.

``contact_pairs`` lists every contact (hydroelastic and point) as the two bodies and the
force between them; the sequenced controller sums the force between the robot and
everything else (``contact_force_between``), and a trial's log records whether the object
touches the hand and how hard (``robot_contact``).
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np


def contact_pairs(plant, inspector, results) -> list[tuple[object, object, float]]:
    """(body index A, body index B, |force| in N) of every contact in ``results`` (a
    ``ContactResults`` of ``plant``; ``inspector`` is the SceneGraph's model inspector)."""
    pairs = []
    for k in range(results.num_hydroelastic_contacts()):
        info = results.hydroelastic_contact_info(k)
        s = info.contact_surface()
        a, b = (
            plant.GetBodyFromFrameId(inspector.GetFrameId(i)).index() for i in (s.id_M(), s.id_N())
        )
        pairs.append((a, b, np.linalg.norm(info.F_Ac_W().translational())))
    for k in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(k)
        pairs.append((info.bodyA_index(), info.bodyB_index(), np.linalg.norm(info.contact_force())))
    return pairs


def contact_force_between(plant, inspector, results, robot: Collection) -> float:
    """Total contact force (N) between the ``robot`` bodies (indices) and any body that is
    neither the robot's nor the world's (the table)."""
    world = plant.world_body().index()
    total = 0.0
    for a, b, f in contact_pairs(plant, inspector, results):
        if (a in robot) != (b in robot) and world not in (a, b):
            total += f
    return float(total)


def robot_contact(plant, inspector, results, body_index, robot: Collection) -> tuple[bool, float]:
    """Whether any ``robot`` body touches the body ``body_index``, and the total contact
    force (N) between them."""
    touching, force = False, 0.0
    for a, b, f in contact_pairs(plant, inspector, results):
        if (a == body_index and b in robot) or (b == body_index and a in robot):
            touching, force = True, force + float(f)
    return touching, force


def touches(plant, inspector, results, body_index, robot: Collection) -> bool:
    """Whether any ``robot`` body is in contact with the body ``body_index``."""
    return robot_contact(plant, inspector, results, body_index, robot)[0]
