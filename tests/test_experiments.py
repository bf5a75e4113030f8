"""The experiments' protocol (``drake_hiergrasp.experiments``): development and test pose
seeds of Table III kept apart, the test run's summary per seed."""

import pytest

from drake_hiergrasp.experiments import grasp_trials
from drake_hiergrasp.experiments.grasp_trials import (
    DEVELOPMENT_SEEDS,
    TEST_SEEDS,
    job_id,
    main,
    summarize,
)
from drake_hiergrasp.provenance import code_of


def test_test_seeds_are_not_development_seeds():
    assert len(TEST_SEEDS) >= 3
    assert not set(TEST_SEEDS) & set(DEVELOPMENT_SEEDS)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--test", "--seeds", "2017"], "development seeds"),
        (["--seeds", "9001"], "--seeds goes with --test"),
        (["--test", "--validation"], "give one"),
    ],
)
def test_the_protocol_is_enforced(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


def _trial(seed, obj, kind, method, success, reason=""):
    return {
        "seed": seed,
        "object": obj,
        "type": kind,
        "method": method,
        "trial": 0,
        "result": {"success": success, "reason": reason},
    }


def test_summary_counts_successes_rates_and_reasons():
    results = [
        _trial(1, "tumbler", "cylinder", "hier-feat", True),
        _trial(1, "tumbler", "cylinder", "point-cloud", False, "object slipped: 3 cm"),
        _trial(1, "ritz_box", "cuboid", "hier-feat", False, "knocked over: 40 deg"),
        _trial(1, "ritz_box", "cuboid", "point-cloud", True),
    ]
    s = summarize(results)
    assert s["methods"] == ["point-cloud", "hier-feat"]
    assert s["objects"] == {
        "tumbler": {"hier-feat": 1, "point-cloud": 0},
        "ritz_box": {"hier-feat": 0, "point-cloud": 1},
    }
    assert s["success_rate"] == {"point-cloud": 0.5, "hier-feat": 0.5}
    assert s["success_rate_by_type"]["cylinder"] == {"point-cloud": 0.0, "hier-feat": 1.0}
    assert s["failure_reasons"] == {
        "point-cloud": {"object slipped": 1},
        "hier-feat": {"knocked over": 1},
    }


def test_a_test_trial_is_named_by_its_seed():
    trial = _trial(7001, "tumbler", "cylinder", "hier-feat", True)
    assert job_id(trial) == "7001/tumbler/hier-feat/0"
    del trial["seed"]
    assert job_id(trial) == "tumbler/hier-feat/0"


def test_a_trials_result_depends_on_the_code_its_workers_run():
    """The trials run in worker processes; the results file's fingerprint still covers the
    simulation, the controller and the features (imported inside the workers' functions)."""
    code = code_of(grasp_trials.__name__)
    for module in ("trials", "control.sequencer", "features.prediction", "scene.build"):
        assert f"drake_hiergrasp.{module}" in code
    assert "drake_hiergrasp.cli" not in code
