"""Judging a grasp trial from its log: pure Python, no simulator.

``drake_hiergrasp.trials.simulate_trial`` logs what happened (the object's pose and the
controller's mode every ``SAMPLE_PERIOD``, whether the object still touches the hand at the
end, the controller's failure reason); ``judge`` decides success and the reason (paper
Section V, made measurable): the object ends at least ``lift_success`` (10 cm) above where
it started and still touches the hand ``hold_time`` (2 s) after the lift.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from drake_hiergrasp.control.sequencer import Mode

SAMPLE_PERIOD = 0.1
"""How often (simulated s) a trial is sampled for its log (and checked for its end)."""


@dataclass
class TrialResult:
    """The outcome of one grasp trial."""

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


@dataclass
class TrialSample:
    """The trial as seen every ``SAMPLE_PERIOD`` of simulated time."""

    time: float
    """Simulated time (s)."""
    mode: Mode
    """The controller's phase."""
    stage: int
    """The controller's arm way point (``SequencedGraspController.stage``)."""
    p_WO: np.ndarray
    """The object's position (m, world)."""
    R_WO: np.ndarray
    """The object's orientation (3x3)."""
    touches_hand: bool = False
    """Some R2 body touches the object (``drake_hiergrasp.scene.contacts``)."""
    contact_force: float = 0.0
    """Total contact force between R2 and the object (N)."""


@dataclass
class TrialLog:
    """What happened in one simulated trial, for ``judge`` to decide on."""

    object_name: str
    method: str
    setup_error: str = ""
    """Why the trial could not be set up (then nothing was simulated)."""
    sim_error: str = ""
    """Why the simulation stopped before the trial ended (Drake refused its state)."""
    p_WO_start: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    """The object's position before the trial (m, world)."""
    R_WO_start: np.ndarray = field(default_factory=lambda: np.eye(3))
    """The object's orientation before the trial."""
    samples: list[TrialSample] = field(default_factory=list)
    """After initialisation (perception), then every ``SAMPLE_PERIOD`` until the end."""
    off_table: bool = False
    """The simulation stopped because the object left the table."""
    p_WO_end: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    """The object's position at the end (m, world)."""
    held: bool = False
    """At the end, some R2 body touches the object (the last sample's ``touches_hand``)."""
    mode_end: Mode = Mode.WAIT
    """The controller's phase at the end."""
    status: str = ""
    """The controller's failure reason, if it failed."""
    sim_time: float = 0.0
    wall_time: float = 0.0
    perception_time: float = 0.0
    """Wall time of perception and grasp points at the start (s)."""
    targets: dict[str, list[float]] = field(default_factory=dict)
    html: str = ""


def judge(log: TrialLog, config) -> TrialResult:
    """Success and its reason from what happened (paper Section V, made measurable): the
    object ends at least ``config.lift_success`` higher than it started and still touches
    the hand once the controller is done; otherwise the first of: set-up error, knocked off
    the table, controller failure, timeout, knocked over before the hand closed, slipped.
    ``config`` is the trial's ``TrialConfig`` (only ``lift_success`` is read)."""
    if log.setup_error:
        return TrialResult(log.object_name, log.method, False, log.setup_error)
    if log.sim_error:
        return TrialResult(
            log.object_name,
            log.method,
            False,
            log.sim_error,
            sim_time=log.sim_time,
            wall_time=log.wall_time,
            perception_time=log.perception_time,
            targets=log.targets,
        )
    modes = [(0.0, log.samples[0].mode.name.lower())]
    moved_before_close = tilt_before_close = 0.0
    disturbed = ""
    for x in log.samples[1:]:
        m = x.mode
        if m.name.lower() != modes[-1][1]:
            modes.append((round(x.time, 3), m.name.lower()))
        if m <= Mode.HAND:
            d = float(np.linalg.norm(x.p_WO - log.p_WO_start))
            moved_before_close = max(moved_before_close, d)
            tilt_before_close = max(tilt_before_close, _angle_deg(x.R_WO, log.R_WO_start))
            if (d > 0.01 or tilt_before_close > 5) and not disturbed:
                disturbed = f"{m.name.lower()} phase (stage {x.stage}) at {x.time:.1f} s"
    sim_time, mode = log.sim_time, log.mode_end
    lift = float(log.p_WO_end[2] - log.p_WO_start[2])
    if log.off_table:
        reason = (
            f"knocked over: the object was pushed off the table in the {mode.name.lower()} "
            f"phase at {sim_time:.1f} s"
        )
    elif mode == Mode.FAILED:
        reason = log.status
    elif mode != Mode.DONE:
        reason = f"timed out after {sim_time:.1f} s in the {mode.name.lower()} phase"
    elif lift >= config.lift_success and log.held:
        reason = ""
    elif lift < 0.01 and (tilt_before_close > 20 or moved_before_close > 0.03):
        reason = (
            f"knocked over: the object moved {moved_before_close * 100:.1f} cm and turned "
            f"{tilt_before_close:.0f} deg before the hand closed (first moved in the "
            f"{disturbed or 'approach'})"
        )
    else:
        reason = f"object slipped: it rose {lift * 100:.1f} cm" + (
            "" if log.held else " and is no longer in the hand"
        )
    return TrialResult(
        log.object_name,
        log.method,
        success=not reason,
        reason=reason,
        lift=lift,
        sim_time=sim_time,
        wall_time=log.wall_time,
        perception_time=log.perception_time,
        modes=modes,
        targets=log.targets,
        html=log.html,
    )


def _angle_deg(R: np.ndarray, R0: np.ndarray) -> float:
    """The angle (deg) of the rotation from R0 to R."""
    R = R @ R0.T
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
