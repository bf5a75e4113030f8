"""The grasp sequencer's phases, driven with synthetic kinematics: no plant, no simulator."""

import copy
import dataclasses

import numpy as np
import pytest

from drake_hiergrasp.control.config import (
    CONTROLLERS_DIR,
    ArmConfig,
    ControllerConfig,
    HandConfig,
    controller_for,
    load_controller_config,
)
from drake_hiergrasp.control.sequencer import (
    JOINTS,
    LIFT_STAGE,
    GraspSequencer,
    GraspTargets,
    Mode,
    Obstacle,
    SequencerState,
)
from drake_hiergrasp.geometry import convex_hull

P_HP = np.array([0.07, 0.0, -0.01])
"""A palm centre in the hand frame."""


class LinearKinematics:
    """A stand-in robot: the hand frame moves with arm joints 0-2 (one metre per radian
    along x, y, z), keeps its orientation, and each tip sits at a fixed offset from the
    hand plus a linear function of the wrist and the thumb's or index's joints."""

    def __init__(self, lower: float = -10.0, upper: float = 10.0):
        n = len(JOINTS)
        self.lower = np.full(n, lower)
        self.upper = np.full(n, upper)
        self.p_0 = np.array([0.4, 0.1, 0.9])
        self.J_H = np.zeros((3, n))
        self.J_H[:, :3] = np.eye(3)
        self.J_T, self.J_I = self.J_H.copy(), self.J_H.copy()
        self.J_T[:, 4:7] = 0.1 * np.eye(3)  # wrist
        self.J_T[:, 7:10] = 0.05 * np.eye(3)  # thumb
        self.J_I[:, 4:7] = 0.1 * np.eye(3)
        self.J_I[:, 11:14] = 0.05 * np.eye(3)  # index
        self.offset = {"T": np.array([0.1, 0.03, -0.03]), "I": np.array([0.12, -0.03, -0.03])}
        self.frames = ("H", "T", "I")
        self.q = np.zeros(n)
        self.nan = False

    def set(self, q):
        self.q = np.array(q, float)

    def _J(self, frame):
        return {"H": self.J_H, "T": self.J_T, "I": self.J_I}[frame]

    def position(self, frame):
        p = self.p_0 + self._J(frame) @ self.q
        return p if frame == "H" else p + self.offset[frame]

    def pose(self, frame):
        return np.eye(3), self.position(frame)

    def jacobian(self, frame, rotational=False):
        if self.nan:
            return np.full((3, len(JOINTS)), np.nan)
        return np.zeros((3, len(JOINTS))) if rotational else self._J(frame).copy()

    def carry(self, R_WG, p_WG, points_W):
        return [p - p_WG + self.position("H") for p in points_W]

    def rotation_error(self, R_target, R):
        return np.zeros(3)


def _targets(p_WH=(0.5, 0.2, 0.95)):
    p_WH = np.array(p_WH, float)
    return GraspTargets(p_WH, p_WH + [0.1, 0.03, -0.03], p_WH + [0.12, -0.03, -0.03])


def _sequencer(config=None, kin=None):
    kin = kin or LinearKinematics()
    seq = GraspSequencer(config or ControllerConfig(), kin, P_HP)
    return seq, kin


def _run(seq, s, t, until, max_time=20.0, contact=lambda: 0.0):
    """Steps with perfect tracking (measured = commanded) until ``until(s)``; returns t."""
    while not until(s) and t < max_time:
        t = round(t + seq.cfg.period, 9)
        seq.step(s, t, s.q_d.copy(), contact)
    return t


def test_start_latches_targets_or_fails_at_once():
    seq, _ = _sequencer()
    s = seq.initial_state()
    assert s.mode == Mode.WAIT
    seq.step(s, 0.01, s.q_d)  # nothing happens before the targets are latched
    assert s.mode == Mode.WAIT and not s.q_d.any()
    q = np.linspace(0, 0.1, len(JOINTS))
    seq.start(s, _targets(), 0.0, q)
    assert s.mode == Mode.ARM and s.stage == 0 and s.status == ""
    np.testing.assert_array_equal(s.q_d, q)
    seq.start(s, GraspTargets.none("no features: too few fired"), 0.0, q)
    assert s.mode == Mode.FAILED and s.status.startswith("no features")
    seq.start(s, _targets((1.5, 0.1, 0.9)), 0.0, q)
    assert s.mode == Mode.FAILED and "unreachable target" in s.status


def test_arm_goes_through_its_way_points_then_hands_over_to_the_hand():
    seq, kin = _sequencer()
    s = seq.initial_state()
    targets = _targets()
    seq.start(s, targets, 0.0, s.q_d)
    stages, t = [], 0.0
    while s.mode == Mode.ARM and t < 20:
        t = _run(seq, s, t, lambda s: s.mode != Mode.ARM or s.stage not in stages[-1:])
        stages.append(s.stage)
    assert s.mode == Mode.HAND, s.status
    assert stages == [0, 1, 2, 0]  # above → pre-grasp → target → (hand phase: stage 0)
    kin.set(s.q_d)
    assert np.linalg.norm(kin.position("H") - targets.p_WH) < seq.cfg.arm.tolerance


def test_a_stalled_arm_hands_over_within_the_stall_tolerance_else_fails():
    # Arm joint 2 (z) stops 2 cm below the target: no way point or target is ever reached.
    targets = _targets()
    for stall, expected in ((0.03, Mode.HAND), (0.0, Mode.FAILED)):
        kin = LinearKinematics()
        kin.upper[2] = targets.p_WH[2] - kin.p_0[2] - 0.02 + ControllerConfig().joint_margin
        seq, _ = _sequencer(ControllerConfig(arm=ArmConfig(stall_tolerance=stall)), kin)
        s = seq.initial_state()
        seq.start(s, targets, 0.0, s.q_d)
        _run(seq, s, 0.0, lambda s: s.mode != Mode.ARM)
        assert s.mode == expected
    assert "controller did not converge: the arm stopped 2.0 cm" in s.status


def test_an_arm_stalled_further_off_hands_over_where_the_rehearsed_hand_reaches_the_tips():
    # Arm joint 2 (z) stops 5 cm below the target, beyond the 3 cm stall tolerance; the
    # wrist (joints 4-6) can still bring the tips down, unless it and the fingers are locked.
    targets = _targets()
    arm = ArmConfig(stall_tolerance=0.03, stall_reach=0.01)
    for reach, locked, expected in (
        (0.01, False, Mode.HAND),
        (0.0, False, Mode.FAILED),
        (0.01, True, Mode.FAILED),
    ):
        kin = LinearKinematics()
        kin.upper[2] = targets.p_WH[2] - kin.p_0[2] - 0.05 + ControllerConfig().joint_margin
        if locked:
            kin.lower[4:] = kin.upper[4:] = 0.0
        cfg = ControllerConfig(arm=dataclasses.replace(arm, stall_reach=reach))
        seq, _ = _sequencer(cfg, kin)
        s = seq.initial_state()
        seq.start(s, targets, 0.0, s.q_d)
        t = _run(seq, s, 0.0, lambda s: s.mode != Mode.ARM)
        assert s.mode == expected, (reach, locked, s.status)
        rehearsed = seq.hand_reach(s.q_d, targets)
        if expected == Mode.HAND:
            assert rehearsed < 0.01
            _run(seq, s, t, lambda s: s.mode != Mode.HAND)  # the real hand phase gets there
            kin.set(s.q_d)
            rms = np.sqrt(
                np.mean(
                    [
                        np.sum((kin.position("T") - targets.p_WT) ** 2),
                        np.sum((kin.position("I") - targets.p_WI) ** 2),
                    ]
                )
            )
            assert rms < cfg.hand.tolerance
        elif locked:
            assert rehearsed == pytest.approx(0.05, abs=0.005)
            assert "the arm stopped 5.0 cm" in s.status


def test_hand_phase_converges_or_times_out_into_closing():
    seq, kin = _sequencer()
    s = seq.initial_state()
    seq.start(s, _targets(), 0.0, s.q_d)
    t = _run(seq, s, 0.0, lambda s: s.mode != Mode.ARM)
    t0 = t
    t = _run(seq, s, t, lambda s: s.mode != Mode.HAND)
    assert s.mode == Mode.CLOSE and t - t0 < seq.cfg.hand.timeout  # the tips converged
    np.testing.assert_array_equal(s.q_close, s.q_d[7:])
    # Tips that cannot get there (fingers and wrist locked): the timeout hands over.
    kin = LinearKinematics()
    kin.lower[4:] = kin.upper[4:] = 0.0
    seq, _ = _sequencer(ControllerConfig(hand=HandConfig(timeout=0.5)), kin)
    s = seq.initial_state()
    far = _targets()
    far.p_WT = far.p_WT + [0, 0.05, 0]
    seq.start(s, far, 0.0, s.q_d)
    t0 = _run(seq, s, 0.0, lambda s: s.mode != Mode.ARM)
    t = _run(seq, s, t0, lambda s: s.mode != Mode.HAND)
    assert s.mode == Mode.CLOSE and t - t0 == pytest.approx(0.5, abs=0.02)


def test_close_then_lift_then_done():
    seq, kin = _sequencer()
    cfg = seq.cfg
    s = seq.initial_state()
    seq.start(s, _targets(), 0.0, s.q_d)
    t = _run(seq, s, 0.0, lambda s: s.mode == Mode.CLOSE)
    q_close = s.q_close.copy()
    t0 = t
    t = _run(seq, s, t, lambda s: s.mode != Mode.CLOSE)
    assert s.mode == Mode.LIFT and s.stage == LIFT_STAGE
    assert t - t0 == pytest.approx(cfg.close.time + 0.3, abs=0.015)
    # The middle, ring and little fingers curled beyond where the hand phase left them
    # (the middle finger's spread did not move).
    assert np.all(s.q_d[15:] > q_close[8:]) and s.q_d[14] == q_close[7]
    np.testing.assert_allclose(s.lift_goal - s.lift_start, [0, 0, cfg.lift.height])
    t0 = t
    t = _run(seq, s, t, lambda s: s.mode != Mode.LIFT)
    assert s.mode == Mode.DONE
    assert t - t0 == pytest.approx(cfg.lift.time + cfg.lift.hold_time, abs=0.015)
    kin.set(s.q_d)
    assert np.linalg.norm(kin.position("H") - s.lift_goal) < 0.01


def test_contact_stops_the_arm_going_in_and_is_asked_only_then():
    seq, _ = _sequencer(ControllerConfig(arm=ArmConfig(contact_stop_force=1.0)))
    s = seq.initial_state()
    seq.start(s, _targets(), 0.0, s.q_d)
    asked = []

    def force():
        asked.append(s.stage)
        return 5.0

    _run(seq, s, 0.0, lambda s: s.mode != Mode.ARM, contact=force)
    assert s.mode == Mode.HAND
    assert asked == [2]  # never asked on the way points; at the target, touched at once


def test_non_finite_input_or_command_fails_the_sequencer():
    seq, kin = _sequencer()
    s = seq.initial_state()
    seq.start(s, _targets(), 0.0, s.q_d)
    bad = s.q_d.copy()
    bad[3] = np.nan
    seq.step(s, 0.01, bad)
    assert s.mode == Mode.FAILED and "simulation diverged" in s.status
    s = seq.initial_state()
    seq.start(s, _targets(), 0.0, s.q_d)
    seq.step(s, 0.01, s.q_d.copy())
    q_before = s.q_d.copy()
    kin.nan = True
    seq.step(s, 0.02, s.q_d.copy())
    assert s.mode == Mode.FAILED and "joint command is not finite" in s.status
    np.testing.assert_array_equal(s.q_d, q_before)  # the last finite command stays


def test_tucked_joints_must_be_hand_joints():
    cfg = load_controller_config(text="preshape: {tucked: {left_ring_joint0: 1.9}}")
    seq, _ = _sequencer(cfg)
    q = seq.tuck(np.zeros(12))
    assert q[10] == 1.9 and np.count_nonzero(q) == 1
    with pytest.raises(ValueError, match="not hand joints"):
        _sequencer(load_controller_config(text="preshape: {tucked: {left_wrist: 1.0}}"))


def test_per_type_defaults_are_yaml_on_the_dataclass_defaults():
    assert {p.stem for p in CONTROLLERS_DIR.glob("*.yaml")} == {"cuboid", "cylinder"}
    cyl, box = controller_for("cylinder"), controller_for("cuboid")
    assert cyl.preshape.approach_flexion == 0.5 and box.preshape.approach_flexion == 1.0
    assert box.preshape.tucked == {"left_ring_joint0": 1.9, "left_little_joint0": 1.9}
    # Only the fields in the files differ from the defaults.
    default = ControllerConfig()
    assert (cyl.close.delta, cyl.close.squeeze) == (0.8, 0.04)
    assert (box.close.delta, box.close.squeeze) == (default.close.delta, default.close.squeeze)
    assert (
        dataclasses.replace(cyl, arm=default.arm, preshape=default.preshape, close=default.close)
        == default
    )
    assert controller_for("sphere") == box
    cfg = load_controller_config(CONTROLLERS_DIR / "cuboid.yaml", "hand: {timeout: 0.5}")
    assert cfg.hand.timeout == 0.5 and cfg.preshape.opening == 0.05


def test_a_copied_state_is_equal_and_independent():
    # Drake clones the state with deepcopy; SequencerState.__deepcopy__ must copy every field
    # (the latched targets are read-only: the copies share them).
    s = SequencerState(
        q_d=np.arange(19.0),
        mode=Mode.CLOSE,
        t_mode=1.5,
        phi=0.25,
        stage=2,
        q_close=np.arange(12.0),
        lift_start=np.ones(3),
        lift_goal=np.full(3, 2.0),
        targets=_targets(),
        status="why",
        retreat=0.03,
    )
    c = copy.deepcopy(s)
    for f in dataclasses.fields(s):
        a, b = getattr(s, f.name), getattr(c, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
            assert a is not b
        elif isinstance(a, GraspTargets):
            assert a is b
        else:
            assert a == b, f.name


def test_an_obstacle_is_the_convex_prism_of_its_points():
    rng = np.random.default_rng(0)
    inside = rng.uniform([0.51, 0.19, 0.8], [0.55, 0.25, 0.99], (50, 3))
    corners = np.array([[0.5, 0.18, 0.9], [0.56, 0.18, 0.9], [0.56, 0.26, 1.0], [0.5, 0.26, 0.9]])
    edge = np.array([[0.53, 0.18, 0.85]])  # on the hull's edge: not a corner
    ob = Obstacle.around(np.concatenate([inside, corners, edge]), top_quantile=1.0)
    np.testing.assert_allclose(ob.footprint, [[0.5, 0.18], [0.56, 0.18], [0.56, 0.26], [0.5, 0.26]])
    assert ob.top == 1.0
    assert ob.clearance(np.array([0.53, 0.22, 0.95])) == pytest.approx(-0.03)  # inside
    assert ob.clearance(np.array([0.47, 0.22, 0.95])) == pytest.approx(0.03)  # beside it
    assert ob.clearance(np.array([0.53, 0.22, 1.02])) == pytest.approx(0.02)  # above it
    assert Obstacle.around(np.array([[0, 0, 1.0], [1, 1, 1], [2, 2, 1]])) is None  # a line
    assert Obstacle.around(np.full((2, 3), np.nan)) is None
    assert len(convex_hull(rng.uniform(0, 1, (200, 2)))) < 200


def _descent(clearance: float):
    """The arm phase's way down (stage 1) onto targets whose thumb passes over a box: the
    thumb's least clearance on the way down, and how far the pre-grasp point moved back."""
    cfg = ControllerConfig()
    cfg.arm = dataclasses.replace(cfg.arm, clearance=clearance)
    seq, kin = _sequencer(cfg)
    s = seq.initial_state()
    targets = _targets()
    # The thumb comes down 8 cm behind its target (x 0.52): a box under it, 5 cm high.
    targets.obstacle = Obstacle(
        np.array([[0.5, 0.18], [0.56, 0.18], [0.56, 0.26], [0.5, 0.26]]), 1.0
    )
    seq.start(s, targets, 0.0, s.q_d)
    t, least = 0.0, np.inf
    while s.mode == Mode.ARM and t < 20:
        t = round(t + seq.cfg.period, 9)
        seq.step(s, t, s.q_d.copy())
        if s.stage == 1:
            kin.set(s.q_d)
            least = min(least, targets.obstacle.clearance(kin.position("T")))
    return least, s.retreat, s.mode


def test_the_way_down_keeps_the_hand_clear_of_the_perceived_object():
    least, retreat, mode = _descent(clearance=0.015)
    assert least > 0.005 and 0.03 < retreat < 0.08 and mode == Mode.HAND
    least, retreat, mode = _descent(clearance=0.0)  # unguarded: the thumb comes down into it
    assert least < -0.01 and retreat == 0.0 and mode == Mode.HAND
