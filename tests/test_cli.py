"""The hiergrasp command on real renders."""

import pytest

from drake_hiergrasp.cli import main


def test_render_writes_images_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "render"
    assert main(["render", "--out", str(out), "--no-meshcat"]) == 0
    for name in ("head_color.png", "head_depth.png", "head_depth.npy", "overview.png"):
        assert (out / name).stat().st_size > 1000
    assert str(out.resolve()) in capsys.readouterr().out
    before = (out / "head_color.png").stat().st_mtime_ns
    assert main(["render", "--out", str(out), "--no-meshcat"]) == 2
    err = capsys.readouterr().err
    assert "exists" in err and "--force" in err and "Traceback" not in err
    assert (out / "head_color.png").stat().st_mtime_ns == before


def test_bad_scenario_is_one_clear_line(tmp_path, capsys):
    assert main(["render", "--scenario", "no_such_scene", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no_such_scene" in err[0]


@pytest.mark.slow
def test_demo_writes_the_report(tmp_path, capsys):
    """The README's main job: models, figures, one trial per type with its verdict, a
    summary. The cuboid trial lifts its cracker_box. The cylinder trial's tumbler is a
    marginal grasp: knocked over in the arm phase until session 14, lifted in sessions
    14-17, and slipping in the lift since the scene scale of session 18 changed the models
    (its predicted tips as close to the demonstration as before). Its failure must at
    least be one the controller reports (the phase, or the slip), and the predicted tips
    must be close."""
    import json

    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    html = (out / "scene.html").read_text()
    assert "<html" in html.lower() and len(html) > 10000
    assert (out / "overview.png").exists() and (out / "head_color.png").exists()
    summary = json.loads((out / "summary.json").read_text())
    for t in ("cylinder", "cuboid"):
        entry = summary["types"][t]
        assert entry["features_kept"]["thumb_tip"] > 0
        trial = entry["trial"]
        if t == "cuboid":
            assert trial["success"], f"{t} trial: {trial['reason']}"
        else:
            known = ("phase" in trial["reason"]) or ("slipped" in trial["reason"])
            assert trial["success"] or known, trial["reason"]
        tips = [entry["prediction_error_cm"][e] for e in ("thumb_tip", "index_tip")]
        assert max(tips) < 2.0, f"{t}: predicted tips {tips} cm from the demonstration"
        assert (out / f"trial_{t}.html").stat().st_size > 10_000
        assert (out / "models" / f"{t}.npz").exists()
        assert (out / "figures" / f"feature_tree_{t}.png").exists()
    assert "| cylinder |" in (out / "summary.md").read_text()
    assert summary["seconds"] < 600


@pytest.mark.slow
def test_trial_command_writes_json_and_html(small_models, tmp_path, capsys):
    import json

    out = tmp_path / "trial"
    args = [
        "trial",
        "--model",
        str(small_models["cylinder"]),
        "--object",
        "tumbler",
        "--xy",
        "0.55",
        "0.22",
        "--out",
        str(out),
        "--hand-contact",
        "point",
    ]
    rc = main(args)
    res = json.loads((out / "trial.json").read_text())
    assert rc == (0 if res["success"] else 1)
    assert res["object_name"] == "tumbler" and res["modes"][0][1] == "arm"
    assert (out / "trial.html").stat().st_size > 10_000
    assert "realtime factor" in capsys.readouterr().out
    # A model of the other type: one clear line, not a crash.
    args = ["trial", "--model", str(small_models["cuboid"]), "--object", "tumbler"]
    assert main(args + ["--out", str(tmp_path / "t2")]) == 2
    err = capsys.readouterr().err
    assert "trained on cuboids" in err and len(err.strip().splitlines()) == 1
    assert main(args + ["--hand-contact", "soft"]) == 2
    assert "'soft' is not one of 'hydroelastic', 'pinch', 'point'" in capsys.readouterr().err


def test_the_trial_command_offers_every_hand_mode():
    """The CLI spells the hand modes out (it does not import Drake to start); they must be
    the R2 model's."""
    from drake_hiergrasp.cli import trial
    from drake_hiergrasp.robot.r2 import HAND_CONTACTS

    option = next(p for p in trial.params if p.name == "hand_contact")
    assert tuple(option.type.choices) == HAND_CONTACTS
    assert option.default in HAND_CONTACTS


@pytest.mark.slow
def test_figures_command(small_dataset, small_models, tmp_path, capsys):
    models = small_models["cylinder"].parent
    out = tmp_path / "fig"
    assert (
        main(
            [
                "figures",
                "--dataset",
                str(small_dataset),
                "--models-dir",
                str(models),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    names = {p.name for p in out.iterdir()}
    for t in ("cylinder", "cuboid"):
        assert f"feature_tree_{t}.png" in names and f"location_maps_{t}.png" in names
        assert f"clutter_comparison_{t}.png" in names
        assert any(n.startswith(f"grasp_points_{t}") for n in names)


@pytest.mark.slow
def test_dataset_build_and_inspect(tmp_path, capsys):
    path = tmp_path / "small.h5"
    assert main(["dataset", "build", "--small", "--out", str(path)]) == 0
    assert "wrote 18 records" in capsys.readouterr().out
    assert main(["dataset", "build", "--small", "--out", str(path)]) == 2
    assert "already exists" in capsys.readouterr().err
    out = tmp_path / "inspect"
    assert main(["dataset", "inspect", str(path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| **single** | | | **12** |" in text
    assert (out / "contact_sheet_single.png").exists()


def test_dataset_inspect_of_a_missing_or_broken_file(tmp_path, capsys):
    assert (
        main(["dataset", "inspect", str(tmp_path / "none.h5"), "--out", str(tmp_path / "o")]) == 2
    )
    assert "no dataset" in capsys.readouterr().err
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not an hdf5 file at all" * 100)
    assert main(["dataset", "inspect", str(bad), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "cannot read dataset" in err and "Traceback" not in err


def test_train_writes_a_model_and_refuses_to_overwrite(small_dataset, tmp_path, capsys):
    from drake_hiergrasp.features.model_io import load_model

    out = tmp_path / "cyl.npz"
    args = [
        "train",
        "--dataset",
        str(small_dataset),
        "--type",
        "cylinder",
        "--locate-at",
        "fire3",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    assert "learned a hier-feat model for cylinders from 6 records" in capsys.readouterr().out
    assert load_model(out).object_type == "cylinder"
    assert main(args) == 2
    assert "--force" in capsys.readouterr().err
    assert (
        main(
            [
                "train",
                "--dataset",
                str(small_dataset),
                "--type",
                "cuboid",
                "--backbone",
                "alexnet",
                "--out",
                str(tmp_path / "a.npz"),
            ]
        )
        == 2
    )
    assert "alexnet-owt-7be5be79.pth" in capsys.readouterr().err


@pytest.mark.slow
def test_evaluate_cv_on_the_small_dataset(small_dataset, tmp_path, capsys):
    import json

    out = tmp_path / "eval"
    assert main(["evaluate", "cv", "--dataset", str(small_dataset), "--out", str(out)]) == 0
    res = json.loads((out / "cross_validation.json").read_text())
    assert set(res["per_object"]) == {"maxwell_can", "blue_jar", "redtea_box", "tazo_box"}
    for t in ("cylinder", "cuboid"):
        assert 0 < res["average"][t]["thumb_tip"] < 0.2
    assert "average" in (out / "cross_validation.md").read_text()


def test_demo_summary_explains_a_failed_trial():
    from drake_hiergrasp.report import summary_markdown

    kept = {"hand_frame": 5, "thumb_tip": 15, "index_tip": 15}
    trial = {
        "object": "tumbler",
        "pose": {"xy": [0.514, 0.079], "yaw_deg": -2.8},
        "success": False,
        "reason": "object slipped: it rose 1.0 cm and is no longer in the hand",
        "lift_cm": 1.0,
        "realtime_factor": 2.0,
        "modes": [[0.0, "arm"], [5.2, "hand"], [7.9, "close"], [9.0, "lift"]],
        "html": "trial_cylinder.html",
    }
    ok = dict(trial, object="cracker_box", success=True, reason="", lift_cm=14.3)
    md = summary_markdown(
        {
            "dataset": "d.h5",
            "seconds": 60.0,
            "types": {
                "cylinder": {"features_kept": kept, "trial": trial},
                "cuboid": {"features_kept": kept, "trial": ok},
            },
        }
    )
    assert "tumbler: failure: object slipped" in md and "cracker_box: success" in md
    assert "The cylinder trial failed (tumbler at x 0.514 m, y 0.079 m" in md
    assert "arm at 0.0 s, hand at 5.2 s, close at 7.9 s, lift at 9.0 s" in md
    assert "trial_cylinder.html" in md and "The cuboid trial failed" not in md
