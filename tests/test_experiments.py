"""The experiments' protocol (``drake_hiergrasp.experiments``): development and test pose
seeds of Table III kept apart, the test run's summary per seed, the nested
cross-validation's choice made without the held-out object."""

import pytest

from drake_hiergrasp.experiments import grasp_trials
from drake_hiergrasp.experiments.comparison import _gap_cell, paired_gap, per_object_cm
from drake_hiergrasp.experiments.grasp_trials import (
    DEVELOPMENT_SEEDS,
    RETIRED_TEST_SEEDS,
    TEST_SEEDS,
    failure_lines,
    failure_table,
    job_id,
    main,
    summarize,
)
from drake_hiergrasp.provenance import code_of


def test_test_seeds_are_not_development_seeds():
    assert len(TEST_SEEDS) >= 3
    assert not set(TEST_SEEDS) & set(DEVELOPMENT_SEEDS)
    # Seeds whose failures were read while choosing a change are development seeds.
    assert set(RETIRED_TEST_SEEDS) <= set(DEVELOPMENT_SEEDS)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--test", "--seeds", "2017"], "development seeds"),
        (["--test", "--seeds", "7001"], "development seeds"),
        (["--seeds", "9001"], "--seeds goes with --test"),
        (["--test", "--validation"], "give one"),
        (["--generated", "--development"], "give one"),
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


def test_failures_split_into_perception_and_control(small_dataset):
    """A failed trial's targets far from the grasp rule's on the true pose (here 6 cm) make
    a perception failure; targets on it (1 cm off) a control failure."""
    from drake_hiergrasp.dataset.store import GraspDataset

    with GraspDataset.open(small_dataset) as ds:
        rec = ds[ds.select(split="novel")[0]]
    X_WC = rec.frame.X_WC
    truth = {"thumb_tip": X_WC.multiply(rec.p_CT), "index_tip": X_WC.multiply(rec.p_CI)}

    def trial(offset, success, reason=""):
        t = _trial(7001, rec.object_name, rec.object_type, "hier-feat", success, reason)
        targets = {k: (v + [offset, 0, 0]).tolist() for k, v in truth.items()}
        t["result"]["targets"] = targets | {"hand_frame": targets["thumb_tip"]}
        return t | {"dataset": str(small_dataset), "record": rec.record_id}

    results = [
        trial(0.06, False, "object slipped: it rose 1 cm"),
        trial(0.01, False, "object slipped: it rose 2 cm"),
        trial(0.01, False, "knocked over: 30 deg"),
        trial(0.02, True),
        _trial(7001, rec.object_name, rec.object_type, "hier-feat", False, "no grasp: ..."),
    ]
    table = failure_table(results)["hier-feat"]
    assert table["object slipped"] == {
        "trials": 2,
        "perception": 1,
        "control": 1,
        "no_targets": 0,
        "median_tip_error_cm": pytest.approx(3.5, abs=1e-6),
    }
    assert table["knocked over"]["control"] == 1
    assert table["success"]["median_tip_error_cm"] == pytest.approx(2.0, abs=1e-6)
    assert table["no grasp"]["no_targets"] == 1
    assert any(
        "| hier-feat | object slipped | 2 | 1 | 1 | 3.5 |" in line
        for line in failure_lines({"hier-feat": table})
    )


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


def test_nested_choice_never_looks_at_the_held_out_object():
    from drake_hiergrasp.experiments.nested_cv import choose, fold_score

    objs = ["a", "b", "c"]

    def pairs(scores):  # scores[(left_out_1, left_out_2)][scored object]
        return {frozenset(k): v for k, v in scores.items()}

    # Without "a" the candidate "x" is better on b and c; the models that saw neither a nor
    # its partner score a itself, and "y" is far better there: the choice for "a" must not
    # use those scores.
    pair_scores = {
        "x": pairs(
            {
                ("a", "b"): {"a": 9.0, "b": 1.0},
                ("a", "c"): {"a": 9.0, "c": 1.0},
                ("b", "c"): {"b": 5.0, "c": 5.0},
            }
        ),
        "y": pairs(
            {
                ("a", "b"): {"a": 0.1, "b": 2.0},
                ("a", "c"): {"a": 0.1, "c": 2.0},
                ("b", "c"): {"b": 1.0, "c": 1.0},
            }
        ),
    }
    chosen, inner = choose(pair_scores, "a", objs)
    assert chosen == "x" and inner == {"x": 1.0, "y": 2.0}
    # For "b": x scores a 9.0 (without a, b) and c 5.0 (without b, c); y 0.1 and 1.0.
    assert choose(pair_scores, "b", objs) == ("y", {"x": 7.0, "y": 0.55})
    # Ties go to the earlier candidate; a fold without a grasp scores infinitely badly.
    tie = {"x": pair_scores["x"], "z": pair_scores["x"]}
    assert choose(tie, "a", objs)[0] == "x"
    e = {"thumb_tip": 0.01, "index_tip": 0.02, "hand_frame": 0.03}
    assert fold_score(e) == pytest.approx(0.02)
    assert fold_score(e | {"hand_frame": float("nan")}) == float("inf")


@pytest.mark.slow
def test_clutter_with_the_object_chosen_grasps_one_object_region(small_dataset, squeezenet):
    """Table II's second clutter protocol: each scene split into its object regions, the
    model's conv-5 features choose one, the grasp is predicted on it alone; both protocols
    share one learned model and give one case per scene."""
    import numpy as np

    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.evaluation import ClutterCriteria, Evaluator
    from drake_hiergrasp.perception.segmentation import segment_object

    with GraspDataset.open(small_dataset) as ds:
        ev = Evaluator(ds, squeezenet, progress=False, workers=1)
        whole = ev.clutter_cases("hier-feat", "cuboid", ClutterCriteria())
        chosen = ev.clutter_cases("hier-feat", "cuboid", ClutterCriteria(), choose=True)
        assert len(ev._clutter_models) == 1
        scenes = ds.select(grasp_type="cuboid", split="clutter")
        assert [c["record"] for c in chosen] == [c["record"] for c in whole]
        assert len(chosen) == len(scenes) > 0
        model = ev.clutter_model("hier-feat", "cuboid")
        for i, case in zip(scenes, chosen):
            r = ev.record(i)
            seg = segment_object(r.frame, model.perception.segmentation)
            mask = ev._chosen_tracer(model, r).p.segmentation.raw_mask
            # The grasp sees one of the scene's object regions, not the whole table top.
            assert len(seg.objects) > 1
            assert any(np.array_equal(mask, o) for o in seg.objects)
            assert mask.sum() < ev.learner().tracer(r).p.segmentation.raw_mask.sum()
            if "failed" not in case:
                assert case["success"] == (
                    case["thumb_tip"] < 0.05
                    and case["index_tip"] < 0.05
                    and case["hand_frame"] < 0.10
                )


def test_table_iis_gap_is_paired_object_by_object():
    """hier-feat's gap to another method is the mean of per-object differences (so the
    same as the gap between their Table II figures), with a bootstrap interval over the
    objects that holds the mean, and is 0 with a 0 interval between equal methods."""
    ours = {"a": 1.0, "b": 2.0, "c": 3.0, "d": 4.0}
    theirs = {"a": 0.5, "b": 2.0, "c": 2.5, "d": 4.0}
    g = paired_gap(ours, theirs)
    assert g["mean_cm"] == pytest.approx(0.25)
    assert 0.0 <= g["low_cm"] <= 0.25 <= g["high_cm"] <= 0.5
    assert paired_gap(ours, ours) == {"mean_cm": 0.0, "low_cm": 0.0, "high_cm": 0.0}
    # Float rounding (the same points, their errors summed in another order) is no gap.
    rounded = {n: v + 3e-16 for n, v in ours.items()}
    assert paired_gap(ours, rounded) == {"mean_cm": 0.0, "low_cm": 0.0, "high_cm": 0.0}
    assert _gap_cell(paired_gap(ours, rounded)) == "0 (the same points)"
    assert _gap_cell(paired_gap(ours, theirs)).startswith("+0.2500 (")
    assert _gap_cell(None) == "-"
    cv = {"per_object": {"a": {"thumb_tip": 0.01, "index_tip": 0.02, "hand_frame": 0.03}}}
    assert per_object_cm(cv) == {"a": pytest.approx(2.0)}
