"""Judging a trial from a synthetic log: no simulator."""

import numpy as np

from drake_hiergrasp.control.sequencer import Mode
from drake_hiergrasp.judging import TrialLog, TrialSample, judge
from drake_hiergrasp.trials import TrialConfig

P0 = np.array([0.6, 0.2, 0.8])


def _log(modes, moved_at=None, lift=0.12, held=True, **kw):
    """One sample per 0.1 s through ``modes``; the object shifts 5 cm at sample
    ``moved_at`` (and stays there) and ends ``lift`` higher."""
    samples = []
    for k, m in enumerate(modes):
        p = P0 + ([0.05, 0, 0] if moved_at is not None and k >= moved_at else 0)
        samples.append(TrialSample(round(0.1 * k, 3), m, 1 if m == Mode.ARM else 0, p, np.eye(3)))
    return TrialLog(
        "tumbler",
        "hier-feat",
        p_WO_start=P0,
        samples=samples,
        p_WO_end=P0 + [0, 0, lift],
        held=held,
        mode_end=modes[-1],
        sim_time=0.1 * (len(modes) - 1),
        **kw,
    )


GRASP = [Mode.ARM] * 3 + [Mode.HAND] * 2 + [Mode.CLOSE] * 2 + [Mode.LIFT] * 2 + [Mode.DONE]


def test_a_lifted_held_object_succeeds_and_the_modes_are_listed():
    res = judge(_log(GRASP), TrialConfig())
    assert res.success and res.reason == "" and res.lift == np.float64(0.12).item()
    assert [m for _, m in res.modes] == ["arm", "hand", "close", "lift", "done"]
    assert res.modes[1] == (0.3, "hand")
    assert not judge(_log(GRASP), TrialConfig(lift_success=0.2)).success


def test_failure_reasons():
    config = TrialConfig()
    knocked = judge(_log(GRASP, moved_at=2, lift=0.0), config)
    assert knocked.reason == (
        "knocked over: the object moved 5.0 cm and turned 0 deg before the hand closed "
        "(first moved in the arm phase (stage 1) at 0.2 s)"
    )
    slipped = judge(_log(GRASP, lift=0.04, held=False), config).reason
    assert slipped == "object slipped: it rose 4.0 cm and is no longer in the hand"
    off = judge(_log(GRASP[:4], off_table=True), config).reason
    assert off.startswith("knocked over: the object was pushed off the table in the hand")
    failed = judge(_log([Mode.ARM, Mode.FAILED], status="unreachable target: ..."), config)
    assert failed.reason == "unreachable target: ..."
    assert judge(_log(GRASP[:6]), config).reason == "timed out after 0.5 s in the close phase"
    setup = judge(TrialLog("tumbler", "hier-feat", setup_error="wrong model: ..."), config)
    assert not setup.success and setup.reason == "wrong model: ..."


def test_a_simulation_drake_stopped_is_a_failed_trial_with_its_reason():
    # What simulate_trial logs when AdvanceTo raised (a diverged contact step): the trial
    # fails with the reason and keeps its targets, so the failure table can still split it.
    log = TrialLog("gen_cuboid_00", "hier-feat", sim_time=3.8)
    log.sim_error = "simulation failed: Drake stopped at 3.79 s in the hand phase (...)"
    log.targets = {"thumb_tip": [0.5, 0.1, 0.8]}
    res = judge(log, TrialConfig())
    assert not res.success and res.reason.startswith("simulation failed")
    assert res.sim_time == 3.8 and res.targets == log.targets


def test_only_drakes_failed_checks_end_a_trial_not_other_exits():
    # pydrake raises its failed checks (a diverged contact step's non-finite state) as
    # SystemExit "Failure at ..."; simulate_trial keeps those as the trial's failure but
    # lets any other exit (sys.exit, a user's interrupt) through.
    from drake_hiergrasp.trials import drake_failure

    drake = SystemExit(
        "Failure at multibody/tree/multibody_tree.cc:1234 in SetPositions(): "
        "condition 'q.allFinite()' failed."
    )
    assert drake_failure(drake)
    assert drake_failure(RuntimeError("MultibodyPlant's discrete update solver failed"))
    assert not drake_failure(SystemExit(0))
    assert not drake_failure(SystemExit("usage: ..."))
    assert not drake_failure(KeyboardInterrupt())
