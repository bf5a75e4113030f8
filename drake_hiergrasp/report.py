"""The demo report and the figures folder: what ``hiergrasp demo`` and ``figures`` write."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from drake_hiergrasp.dataset.generate import _with_object_sets, demo_config, generate
from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.errors import LearningError
from drake_hiergrasp.features.learning import FeatureLearner
from drake_hiergrasp.features.model import FeatureConfig, GraspModel
from drake_hiergrasp.features.model_io import load_model, save_model
from drake_hiergrasp.features.prediction import predict
from drake_hiergrasp.features.tracing import Tracer
from drake_hiergrasp.figures import (
    clutter_comparison,
    feature_tree,
    location_maps,
    save_prediction,
)
from drake_hiergrasp.perception.backbones import Backbone, make_backbone
from drake_hiergrasp.perception.masked_cnn import perceive
from drake_hiergrasp.scene.objects import load_object_set
from drake_hiergrasp.scene.scenario import load_scenario
from drake_hiergrasp.trials import TrialConfig, placed_object, run_trial

GRASP_TYPES = ("cylinder", "cuboid")


def learn_models(
    ds: GraspDataset, net: Backbone, models_dir: Path | None, method: str = "hier-feat"
) -> dict[str, GraspModel]:
    """One model per grasp type from all single-object records (loaded when cached)."""
    models = {}
    for t in GRASP_TYPES:
        path = models_dir / f"{t}.npz" if models_dir and method == "hier-feat" else None
        if path is not None and path.exists():
            models[t] = load_model(path, backbone=net.name)
            continue
        records = [ds[i] for i in ds.select(grasp_type=t, split="single")]
        models[t] = FeatureLearner(net, FeatureConfig()).learn(
            records,
            method,
            progress=lambda r, t=t: tqdm(r, desc=f"learning {t}s ({method})", unit="record"),
        )
        if path is not None:
            save_model(models[t], path)
    return models


def _safe_predict(model, net, frame):
    try:
        return predict(model, net, frame)
    except LearningError:
        return None


def write_figures(
    dataset_path: Path,
    out: Path,
    models_dir: Path | None = None,
    net: Backbone | None = None,
    models: dict[str, GraspModel] | None = None,
    compare: bool = True,
) -> list[Path]:
    """Feature trees, location maps, predictions on test frames, clutter comparison."""
    net = net or make_backbone()
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    with GraspDataset.open(dataset_path) as ds:
        models = models or learn_models(ds, net, models_dir)
        baselines = learn_models(ds, net, None, "baseline") if compare else {}
        for t, model in models.items():
            paths.append(feature_tree(model, out / f"feature_tree_{t}.png"))
            tests = [ds[i] for i in ds.select(grasp_type=t, split="novel")][:2]
            tests += [ds[i] for i in ds.select(grasp_type=t, split="clutter")][:2]
            for k, r in enumerate(tests):
                pred = _safe_predict(model, net, r.frame)
                if pred is not None:
                    paths.append(
                        save_prediction(
                            out / f"grasp_points_{t}_{k}.png",
                            r.frame.color,
                            r.frame.K,
                            pred,
                            f"{r.record_id}: hier-feat grasp points and votes",
                        )
                    )
            thumb = next((f for f in model.effectors["thumb_tip"].features if len(f) == 3), None)
            if tests and thumb is not None:
                tracer = Tracer(net, perceive(tests[0].frame, net, model.perception))
                paths.append(location_maps(tracer, tuple(thumb), out / f"location_maps_{t}.png"))
            clutter = [ds[i] for i in ds.select(grasp_type=t, split="clutter")][:3]
            if compare and clutter:
                rows = [
                    (
                        r.frame.color,
                        r.frame.K,
                        {
                            "hier-feat": _safe_predict(model, net, r.frame),
                            "baseline": _safe_predict(baselines[t], net, r.frame),
                        },
                    )
                    for r in clutter
                ]
                paths.append(clutter_comparison(rows, out / f"clutter_comparison_{t}.png"))
    return paths


def run_demo(out: Path, dataset_path: Path, echo=print) -> dict:
    """The main job on the built-in default: the demo dataset (``demo_config``, built when
    ``dataset_path`` is missing) → models → figures → one simulated grasp trial per type, on
    the first novel scene of that type → ``summary.md``. Returns the summary's numbers.

    The trials render their objects in the texture style the dataset's records have
    (``DatasetConfig.object_textures``), so the models see in the simulated trial the kind
    of appearance they learned from."""
    import torch

    torch.set_num_threads(2)
    t0 = time.perf_counter()
    if not dataset_path.exists():
        echo(f"building the demo dataset {dataset_path} ...")
        generate(demo_config(), dataset_path)
    net = make_backbone()
    summary: dict = {"dataset": str(dataset_path), "types": {}}
    models_dir = out / "models"
    models_dir.mkdir(parents=True, exist_ok=True)
    with GraspDataset.open(dataset_path) as ds:
        models = learn_models(ds, net, models_dir)
        novel = {t: [ds[i] for i in ds.select(grasp_type=t, split="novel")] for t in models}
        style = str(ds.config.get("object_textures", ""))
    echo("drawing figures ...")
    write_figures(dataset_path, out / "figures", net=net, models=models, compare=False)
    specs = load_object_set("novel")
    object_set = (
        _with_object_sets(load_scenario("default"), specs, texture_style=style).object_set
        if style
        else "novel"
    )
    summary["trial_textures"] = style or "the object set's own"
    for t, model in models.items():
        entry = {"features_kept": {e: len(m.features) for e, m in model.effectors.items()}}
        if novel[t]:
            r = novel[t][0]
            pred = _safe_predict(model, net, r.frame)
            if pred is not None:
                entry["prediction_error_cm"] = {
                    e: float(100 * np.linalg.norm(pred.points_C[e] - r.targets_C[e]))
                    for e in pred.points_C
                }
                save_prediction(
                    out / f"grasp_points_{t}.png", r.frame.color, r.frame.K, pred, r.record_id
                )
            echo(f"simulating a grasp trial on {r.object_name} ...")
            cfg = TrialConfig(
                object_name=r.object_name,
                object_set=object_set,
                pose=placed_object(specs[r.object_name], r.X_WO),
                html=str(out / f"trial_{t}.html"),
            )
            res = run_trial(cfg, model, net)
            entry["trial"] = {
                "object": r.object_name,
                "pose": {"xy": list(cfg.pose.xy), "yaw_deg": cfg.pose.yaw_deg},
                "success": res.success,
                "reason": res.reason,
                "lift_cm": 100 * res.lift,
                "realtime_factor": res.realtime_factor,
                "modes": [[float(tm), str(m)] for tm, m in res.modes],
                "html": Path(cfg.html).name,
            }
            echo(f"  {trial_outcome(entry['trial'])}")
        summary["types"][t] = entry
    summary["seconds"] = time.perf_counter() - t0
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "summary.md").write_text(summary_markdown(summary))
    return summary


def trial_outcome(trial: dict) -> str:
    """One line: the object, success or the failure's reason, the lift."""
    verdict = "success" if trial["success"] else f"failure: {trial['reason']}"
    return f"{trial['object']}: {verdict} (lift {trial['lift_cm']:.1f} cm)"


def summary_markdown(summary: dict) -> str:
    textures = summary.get("trial_textures", "the object set's own")
    lines = [
        "# drake_hiergrasp demo",
        "",
        f"Demo dataset `{summary['dataset']}`; one hier-feat model per grasp type; one "
        "simulated grasp trial per type on a novel object, textured as the dataset's "
        f"records are ({textures}). Figures in `figures/`, trial recordings in "
        "`trial_*.html` (open in a browser).",
        "",
        "| type | features kept (hand/thumb/index) | error on a novel frame (cm) | trial |",
        "|---|---|---|---|",
    ]
    failures = []
    for t, e in summary["types"].items():
        k = e["features_kept"]
        err = e.get("prediction_error_cm")
        err_s = (
            "/".join(f"{err[x]:.1f}" for x in ("hand_frame", "thumb_tip", "index_tip"))
            if err
            else "no grasp"
        )
        tr = e.get("trial", {})
        tr_s = f"{trial_outcome(tr)}, realtime factor {tr['realtime_factor']:.2f}" if tr else "-"
        lines.append(
            f"| {t} | {k['hand_frame']}/{k['thumb_tip']}/{k['index_tip']} | {err_s} | {tr_s} |"
        )
        if tr and not tr["success"]:
            failures.append((t, tr))
    for t, tr in failures:
        pose = tr.get("pose", {})
        where = (
            f" at x {pose['xy'][0]:.3f} m, y {pose['xy'][1]:.3f} m, yaw {pose['yaw_deg']:.0f} deg"
            if pose
            else ""
        )
        phases = ", ".join(f"{m} at {tm:.1f} s" for tm, m in tr.get("modes", []))
        lines += [
            "",
            f"The {t} trial failed ({tr['object']}{where}): {tr['reason']}.",
            f"The controller's phases: {phases or 'none'}. "
            f"`{tr.get('html', f'trial_{t}.html')}` shows the trial.",
        ]
    lines += ["", f"Took {summary['seconds'] / 60:.1f} min.", ""]
    return "\n".join(lines)
