"""Shared set-up of the experiments: options, dataset, backbone, results files.

Results go to ``experiments/results/`` of the current working directory (or ``--out``),
never inside the installed package, so an experiment run from a non-editable install
writes where its user stands.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

from drake_hiergrasp.errors import UsageError

RESULTS = Path("experiments") / "results"
"""Default results folder, relative to the current working directory."""

PACKAGE_DIR = Path(__file__).resolve().parent


def parser(doc: str, prog: str | None = None) -> argparse.ArgumentParser:
    """The options every experiment shares (dataset, backbone, ``--locate-at``, ``--out``);
    ``prog`` names the command in ``--help`` (``hiergrasp evaluate cv``, or the script)."""
    p = argparse.ArgumentParser(
        prog=prog,
        description=doc.splitlines()[0],
        epilog="\n".join(doc.splitlines()[1:]).strip() or None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--dataset",
        default="data/r2_grasps.h5",
        help="dataset file (build it with 'hiergrasp dataset build')",
    )
    p.add_argument("--backbone", default="squeezenet1_1")
    p.add_argument(
        "--locate-at",
        default="image",
        help="where a feature's path ends: 'image' or an early layer's name",
    )
    p.add_argument(
        "--locate-by",
        default="mean",
        help="where in its gradient map a feature is located (FeatureConfig.locate_by: "
        "mean, the paper's, or one of features.tracing.LOCATE_BY)",
    )
    p.add_argument(
        "--parent-unit",
        default="consensus",
        help="where a feature's path starts at prediction (FeatureConfig.parent_unit: "
        "consensus, the default, or max, the paper's)",
    )
    p.add_argument(
        "--crop-size",
        type=int,
        default=None,
        help="side of the network input in pixels (CropConfig.size; larger: finer features)",
    )
    p.add_argument(
        "--scene-scale",
        type=float,
        default=None,
        help="largest enlargement of the input where a mask holds several objects "
        "(CropConfig.scene_scale; 1: every input is --crop-size)",
    )
    p.add_argument(
        "--out", type=Path, default=RESULTS, help=f"results folder (default: ./{RESULTS})"
    )
    return p


def feature_config(
    locate_at: str = "image", locate_by: str = "mean", parent_unit: str = "consensus"
):
    """The ``FeatureConfig`` of the experiments' options."""
    from drake_hiergrasp.features.model import FeatureConfig
    from drake_hiergrasp.features.tracing import LOCATE_BY, PARENT_UNITS

    if locate_by not in LOCATE_BY:
        raise UsageError(f"--locate-by {locate_by}: choose from {', '.join(LOCATE_BY)}")
    if parent_unit not in PARENT_UNITS:
        raise UsageError(f"--parent-unit {parent_unit}: choose from {', '.join(PARENT_UNITS)}")
    return FeatureConfig(locate_at=locate_at, locate_by=locate_by, parent_unit=parent_unit)


def perception_config(crop_size: int | None = None, scene_scale: float | None = None):
    """The ``PerceptionConfig`` of the experiments' options (None: the default's)."""
    from drake_hiergrasp.perception.masked_cnn import CropConfig, PerceptionConfig

    crop = {"size": crop_size, "scene_scale": scene_scale}
    crop = {k: v for k, v in crop.items() if v is not None}
    if crop.get("scene_scale", 1.0) < 1.0:
        raise UsageError(f"--scene-scale {scene_scale}: must be at least 1 (1: off)")
    return PerceptionConfig(crop=CropConfig(**crop)) if crop else PerceptionConfig()


def argv_or_sys(argv: list[str] | None) -> list[str]:
    """``argv`` as given, or the process's own arguments (a script run directly)."""
    return list(sys.argv[1:] if argv is None else argv)


def command(script: str, argv: list[str], prog: str | None = None) -> str:
    """The command line that reproduces a results file (written at its top): ``prog``
    (``hiergrasp evaluate cv``) when the experiment was run by that name, else the script."""
    return " ".join([*(prog.split() if prog else ["python", f"experiments/{script}.py"]), *argv])


def commit() -> str:
    """The short commit of the code this process imports, or ``"unknown"`` when the package
    is not a git checkout's tracked file (a non-editable install, a copy, no git)."""
    try:
        tracked = subprocess.run(
            ["git", "ls-files", "--error-unmatch", Path(__file__).name],
            capture_output=True,
            cwd=PACKAGE_DIR,
            timeout=10,
        )
        if tracked.returncode != 0:
            return "unknown"
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=PACKAGE_DIR,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head or "unknown"


def evaluator(args: argparse.Namespace):
    """An ``Evaluator`` on ``args.dataset`` with ``args.backbone`` (two torch threads)."""
    import torch

    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.evaluation import Evaluator
    from drake_hiergrasp.perception.backbones import make_backbone

    torch.set_num_threads(2)
    ds = GraspDataset.open(args.dataset)
    return Evaluator(
        ds,
        make_backbone(args.backbone),
        feature_config(args.locate_at, args.locate_by, args.parent_unit),
        perception_config(args.crop_size, args.scene_scale),
    )


def write(args: argparse.Namespace, stem: str, result: dict, markdown: str, cmd: str) -> None:
    """Writes ``<stem>.json`` and ``<stem>.md`` to ``args.out`` (with the command that
    reproduces them, the commit, the code's fingerprint, the machine and the date).

    The fingerprint (``"code"``, ``drake_hiergrasp.provenance``) covers the calling
    experiment's module and everything of the package it imports, so a test can tell when
    the file is older than the code it measures."""
    import torch

    from drake_hiergrasp.provenance import code_of, loaded_code

    caller = sys._getframe(1).f_globals.get("__name__", "")
    code = code_of(caller) if caller.startswith("drake_hiergrasp.") else loaded_code()

    args.out.mkdir(parents=True, exist_ok=True)
    result = result | {
        "command": cmd,
        "commit": result.get("commit") or commit(),
        "code": result.get("code") or code,
        "machine": platform.processor() or platform.machine(),
        "torch_threads": torch.get_num_threads(),
        "date": time.strftime("%Y-%m-%d"),
    }
    (args.out / f"{stem}.json").write_text(json.dumps(result, indent=1) + "\n")
    (args.out / f"{stem}.md").write_text(f"<!-- reproduce: {cmd} -->\n\n{markdown}\n")
    print(markdown)
    print(f"wrote {args.out / stem}.json and .md")


def evaluator_worker(
    dataset: str,
    backbone: str,
    locate_at: str,
    learner_workers: int | None,
    locate_by: str = "mean",
    crop_size: int | None = None,
    parent_unit: str = "consensus",
    scene_scale: float | None = None,
):
    """``setup`` of an evaluation worker (once per process): an ``Evaluator`` on the
    dataset file (read at the same path on every machine), its perception memoised across
    the folds this worker runs."""
    import torch

    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.evaluation import Evaluator
    from drake_hiergrasp.perception.backbones import make_backbone

    torch.set_num_threads(2 if learner_workers is None else 1)
    return Evaluator(
        GraspDataset.open(dataset),
        make_backbone(backbone),
        feature_config(locate_at, locate_by, parent_unit),
        perception_config(crop_size, scene_scale),
        progress=False,
        workers=learner_workers,
    )


def evaluation_job(ev, job: dict) -> dict:
    """``work`` of an evaluation worker: one cross-validation fold (``kind`` "cv") or one
    grasp type's clutter cases (``kind`` "clutter")."""
    if job["kind"] == "cv":
        return ev.cv_fold(job["method"], job["type"], job["object"])
    from drake_hiergrasp.features.evaluation import ClutterCriteria

    args = (job["method"], job["type"], ClutterCriteria())
    # Both protocols on one learned model: the whole scene in one mask (the paper's) and
    # the object chosen by the conv-5 features first (``grasp_in_scene``'s).
    return {"cases": ev.clutter_cases(*args), "cases_chosen": ev.clutter_cases(*args, True)}


def run_evaluation(
    args: argparse.Namespace, runner, methods: list[str], clutter: bool = False
) -> dict:
    """Table I's folds (and with ``clutter`` Table II's clutter cases) of each method as
    jobs on ``runner`` (``drake_hiergrasp.jobs``); ``{"cv": {method: result}, "clutter":
    {method: result}, "clutter_chosen": {method: result}}`` in the shapes of
    ``Evaluator.cross_validation`` and ``.clutter`` (``clutter_chosen``: ``choose=True``).
    A job that failed raises ``ExperimentError`` naming it (a table with a hole in it would
    be wrong)."""
    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.errors import HiergraspError
    from drake_hiergrasp.features.evaluation import clutter_summary, cv_summary
    from drake_hiergrasp.jobs import Job, run_jobs

    with GraspDataset.open(args.dataset) as ds:
        folds = [
            (t, name)
            for t in ("cylinder", "cuboid")
            for name in ds.objects(split="single", grasp_type=t)
        ]
    jobs = [
        Job(f"cv/{m}/{t}/{name}", {"kind": "cv", "method": m, "type": t, "object": name})
        for m in methods
        for t, name in folds
    ]
    if clutter:
        jobs += [
            Job(f"clutter/{m}/{t}", {"kind": "clutter", "method": m, "type": t})
            for m in methods
            for t in ("cylinder", "cuboid")
        ]
    learner_workers = None if (runner.workers == 0 and not runner.ray) else 1
    signature = {
        "dataset": str(args.dataset),
        "dataset_bytes": Path(args.dataset).stat().st_size,
        "backbone": args.backbone,
        "locate_at": args.locate_at,
        "locate_by": args.locate_by,
        "crop_size": args.crop_size,
        "parent_unit": args.parent_unit,
        "scene_scale": args.scene_scale,
    }
    t0 = time.perf_counter()
    out = run_jobs(
        jobs,
        evaluation_job,
        runner,
        setup=evaluator_worker,
        shared=(
            str(args.dataset),
            args.backbone,
            args.locate_at,
            learner_workers,
            args.locate_by,
            args.crop_size,
            args.parent_unit,
            args.scene_scale,
        ),
        signature=signature,
        desc="folds",
    )
    failed = [o for o in out.values() if not o.ok]
    if failed:
        raise HiergraspError(
            f"{len(failed)} of {len(out)} jobs failed, first {failed[0].id}: "
            f"{failed[0].error.splitlines()[0]} (rerun with --resume to run only those)"
        )
    seconds = time.perf_counter() - t0
    res: dict = {"cv": {}, "clutter": {}, "clutter_chosen": {}}
    for m in methods:
        per_object = {name: out[f"cv/{m}/{t}/{name}"].result for t, name in folds}
        res["cv"][m] = cv_summary(m, per_object, folds) | {"seconds": seconds}
        if clutter:
            for key, field in (("clutter", "cases"), ("clutter_chosen", "cases_chosen")):
                cases = [
                    c for t in ("cylinder", "cuboid") for c in out[f"clutter/{m}/{t}"].result[field]
                ]
                res[key][m] = clutter_summary(m, cases)
    return res


def model_bytes(model) -> bytes:
    """A learned model as its ``.npz`` file's bytes (``save_model``), to send to workers."""
    import tempfile

    from drake_hiergrasp.features.model_io import save_model

    with tempfile.TemporaryDirectory(prefix="hiergrasp_model_") as tmp:
        return Path(save_model(model, Path(tmp) / "model.npz")).read_bytes()


def load_models(model_files: dict) -> dict:
    """{grasp type: model} from {grasp type: ``.npz`` bytes} (``model_bytes``)."""
    import tempfile

    from drake_hiergrasp.features.model_io import load_model

    models = {}
    with tempfile.TemporaryDirectory(prefix="hiergrasp_models_") as tmp:
        for t, data in model_files.items():
            path = Path(tmp) / f"{t}.npz"
            path.write_bytes(data)
            models[t] = load_model(path)
    return models
