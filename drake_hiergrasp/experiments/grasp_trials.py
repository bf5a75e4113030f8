"""Paper Table III: simulated grasp trials on the 10 novel objects, hier-feat vs point cloud.

Reproduce:  .venv/bin/python experiments/grasp_trials.py [--workers 2]
       (or .venv/bin/hiergrasp evaluate trials [options])
(needs data/r2_grasps.h5: '.venv/bin/hiergrasp dataset build')

One model per grasp type is learned from all 60 single-object records of the training
objects of that type (cached in data/models/). Each novel object is tried at the 5 resting
poses of its records in the dataset's ``novel`` split (random poses on the table, drawn when
the dataset was built), by both methods: the same poses for both. The head camera renders
the scene, the diagram perceives, pre-shapes, closes and lifts; a trial succeeds when the
object ends at least 10 cm higher and still in the hand 2 s after the lift.
Writes experiments/results/grasp_trials.{json,md} and one meshcat HTML per object (its
first hier-feat trial) to results/grasp_trials/. The trials are jobs of
``drake_hiergrasp.jobs`` (``--workers``, ``--ray``, ``--ray-address``): each trial's outcome
is appended to grasp_trials.jsonl as it arrives, and ``--resume`` skips those that have one.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np

from drake_hiergrasp.experiments.common import argv_or_sys, command, load_models, parser, write
from drake_hiergrasp.jobs import add_runner_options, runner_from_args

PAPER = {
    "point-cloud": {"cylinder": 0.36, "cuboid": 0.52},
    "hier-feat": {"cylinder": 1.0, "cuboid": 0.96},
}
VALIDATION_SEED = 4242
VALIDATION_POSES = Path("data/novel_validation_poses.h5")
DEVELOPMENT_SEED = 3131
DEVELOPMENT_POSES = Path(f"data/novel_dev_poses_{DEVELOPMENT_SEED}.h5")
RETIRED_TEST_SEEDS = (7001, 7002, 7003)
"""Table III's test seeds until session 23. The rehearsed stall hand-over
(``ArmConfig.stall_reach``) was looked for after their failures had been read (arms that
stopped 3.0-3.8 cm short), so they count as development seeds from then on."""
DEVELOPMENT_SEEDS = (2017, VALIDATION_SEED, DEVELOPMENT_SEED, *RETIRED_TEST_SEEDS)
"""Pose seeds that may be looked at while choosing the controller's defaults and the
experiments' settings: the dataset's own novel poses (seed 2017), the validation check's
(seed 4242), the development check's (seed 3131, added when the first two had saturated)
and the retired test seeds. Results on them are development results."""
TEST_SEEDS = (7004, 7005, 7006)
"""Pose seeds for reporting Table III (``--test``): fixed before any of them was run (in
session 23, when ``RETIRED_TEST_SEEDS`` were retired), never used to choose anything. A
change is measured on them once."""
GENERATED_SET = "generated_test"
"""``--generated``: the 20 generated test objects (``scene.generated``)."""
GENERATED_SEED = 7101
"""``--generated``: their pose seed (a test seed)."""
GENERATED_PER_OBJECT = 3


def novel_poses(seed: int, per_object: int, path: Path, object_set: str = "novel") -> Path:
    """Novel-object scenes at ``per_object`` random resting poses per object of
    ``object_set``, drawn with ``seed``: the dataset generator's ``novel`` split alone (made
    once, kept at ``path``)."""
    from drake_hiergrasp.dataset.generate import DatasetConfig, generate

    if not path.exists():
        print(f"generating the poses of seed {seed} into {path} ...", flush=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        generate(
            DatasetConfig(
                seed=seed,
                records_per_object=0,
                clutter_per_type=0,
                novel_per_object=per_object,
                novel_set=object_set,
            ),
            path,
        )
    return path


def validation_poses(path: Path) -> Path:
    """Novel-object scenes at poses the controller defaults were not chosen on (3 per
    object, seed ``VALIDATION_SEED``)."""
    return novel_poses(VALIDATION_SEED, 3, path)


def test_poses(seed: int) -> Path:
    """The test poses of ``seed``: 5 per novel object, in ``data/novel_test_poses_<seed>.h5``."""
    return novel_poses(seed, 5, Path(f"data/novel_test_poses_{seed}.h5"))


def trained_model(dataset: str, grasp_type: str, models_dir: Path, backbone):
    """The hier-feat model of ``grasp_type`` from all training records (cached)."""
    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.learning import FeatureLearner
    from drake_hiergrasp.features.model import FeatureConfig
    from drake_hiergrasp.features.model_io import load_model, save_model

    path = models_dir / f"{grasp_type}.npz"
    if path.exists():
        return load_model(path, backbone=backbone.name)
    with GraspDataset.open(dataset) as ds:
        records = [ds[i] for i in ds.select(grasp_type=grasp_type, split="single")]
    print(f"learning the {grasp_type} model from {len(records)} records ...", flush=True)
    model = FeatureLearner(backbone, FeatureConfig()).learn(records)
    save_model(model, path)
    return model


def trial_worker(model_files: dict, backbone: str) -> dict:
    """``setup`` of a trial worker (once per process): the backbone and the models, given
    as their ``.npz`` bytes ({grasp type: bytes}) so that workers on other machines need
    no copy of the models folder."""
    import torch

    from drake_hiergrasp.perception.backbones import make_backbone

    torch.set_num_threads(1)
    return {"net": make_backbone(backbone), "models": load_models(model_files)}


def trial_job(state: dict, job: dict) -> dict:
    """``work`` of a trial worker: one simulated trial (``run_trial``), its result as a
    dict."""
    from drake_hiergrasp.scene.scenario import PlacedObject
    from drake_hiergrasp.trials import TrialConfig, demonstration_targets, run_trial

    model = state["models"][job["type"]]
    cfg = TrialConfig(
        object_name=job["object"],
        object_set=job.get("object_set", "novel"),
        pose=PlacedObject(**job["pose"]),
        method=job["method"],
        html=job.get("html", ""),
    )
    if job.get("max_time"):
        cfg.max_time = float(job["max_time"])
    if job.get("hand_from_tips") is not None:
        cfg.hand_from_tips = float(job["hand_from_tips"])
    if job.get("contact_model"):
        cfg.contact_model = str(job["contact_model"])
    if job.get("hand_contact"):
        cfg.hand_contact = str(job["hand_contact"])
    if job["method"] == "oracle":
        from drake_hiergrasp.dataset.store import GraspDataset

        with GraspDataset.open(job["dataset"]) as ds:
            record = ds[ds.index_of(job["record"])]
        cfg.oracle_targets = demonstration_targets(record, model)
    return run_trial(cfg, model, state["net"]).as_dict()


def job_id(job: dict) -> str:
    """A trial's stable id: (pose seed,) object, method and trial index."""
    seed = f"{job['seed']}/" if "seed" in job else ""
    return f"{seed}{job['object']}/{job['method']}/{job['trial']}"


def summarize(results: list[dict]) -> dict:
    """Successes per object and method, success rates (all, per grasp type) and failure
    reasons of trial results."""
    objects: dict = defaultdict(lambda: defaultdict(int))
    per_type: dict = defaultdict(lambda: defaultdict(list))
    reasons: dict = defaultdict(lambda: defaultdict(int))
    for j in results:
        r = j["result"]
        objects[j["object"]][j["method"]] += int(r["success"])
        per_type[j["type"]][j["method"]].append(r["success"])
        if not r["success"]:
            reasons[j["method"]][r["reason"].split(":")[0]] += 1
    methods = [
        m for m in ("point-cloud", "hier-feat", "oracle") if any(j["method"] == m for j in results)
    ]
    return {
        "methods": methods,
        "objects": {o: dict(v) for o, v in objects.items()},
        "success_rate": {
            m: sum(sum(per_type[t][m]) for t in per_type)
            / max(1, sum(len(per_type[t][m]) for t in per_type))
            for m in methods
        },
        "success_rate_by_type": {
            t: {m: sum(v[m]) / max(1, len(v[m])) for m in methods} for t, v in per_type.items()
        },
        "failure_reasons": {m: dict(v) for m, v in reasons.items()},
    }


PERCEPTION_ERROR = 0.04
"""A failed trial whose larger tip target error (against the grasp rule on the object's
true pose) exceeds this (m) counts as perception's failure in ``failure_table``; within
it, as the controller's. Twice the real-frame benchmark's surface distance: successful
hier-feat trials have a median error of about 2.5 cm, so errors of that size are ones the
controller copes with."""


def tip_errors(results: list[dict]) -> list[float | None]:
    """Per trial, the larger distance (m) of its thumb and index targets from the grasp
    rule's on the object's true pose (the scene record's demonstration targets); None
    where the trial had no targets or its record holds no demonstration."""
    from drake_hiergrasp.dataset.store import GraspDataset

    out: list[float | None] = [None] * len(results)
    by_file: dict = defaultdict(list)
    for k, j in enumerate(results):
        if j["result"].get("targets") and j.get("dataset") and j.get("record"):
            by_file[j["dataset"]].append(k)
    for path, ks in by_file.items():
        with GraspDataset.open(path) as ds:
            for k in ks:
                r = ds[ds.index_of(results[k]["record"])]
                X_WC = r.frame.X_WC
                truth = {"thumb_tip": X_WC.multiply(r.p_CT), "index_tip": X_WC.multiply(r.p_CI)}
                got = results[k]["result"]["targets"]
                if not all(np.all(np.isfinite(v)) for v in truth.values()) or not all(
                    np.all(np.isfinite(np.asarray(got[t], float))) for t in truth
                ):
                    continue
                out[k] = max(float(np.linalg.norm(np.asarray(got[t]) - truth[t])) for t in truth)
    return out


def failure_table(results: list[dict]) -> dict:
    """Failures by method and reason, each split into perception's (a tip target more
    than ``PERCEPTION_ERROR`` from the grasp rule's) and the controller's (targets
    within it), with the median of the larger tip error (cm); successes' median beside
    them for scale."""
    errs = tip_errors(results)
    table: dict = defaultdict(lambda: defaultdict(list))
    for j, e in zip(results, errs):
        r = j["result"]
        reason = "success" if r["success"] else r["reason"].split(":")[0]
        table[j["method"]][reason].append(e)

    def row(es):
        known = [e for e in es if e is not None]
        return {
            "trials": len(es),
            "perception": sum(e > PERCEPTION_ERROR for e in known),
            "control": sum(e <= PERCEPTION_ERROR for e in known),
            "no_targets": len(es) - len(known),
            "median_tip_error_cm": 100 * float(np.median(known)) if known else None,
        }

    return {m: {reason: row(es) for reason, es in v.items()} for m, v in table.items()}


def failure_lines(table: dict) -> list[str]:
    """``failure_table`` as Markdown."""
    lines = [
        f"Failures by reason: perception's (a tip target more than "
        f"{100 * PERCEPTION_ERROR:.0f} cm from the grasp rule's on the true pose) or the "
        "controller's (targets within it); the larger tip error's median:",
        "",
        "| method | outcome | trials | perception | control | median tip error (cm) |",
        "|---|---|---|---|---|---|",
    ]
    for m, v in table.items():
        for reason in sorted(v, key=lambda x: (x == "success", x)):
            r = v[reason]
            med = "-" if r["median_tip_error_cm"] is None else f"{r['median_tip_error_cm']:.1f}"
            lines.append(
                f"| {m} | {reason} | {r['trials']} | {r['perception']} | {r['control']} | {med} |"
            )
    return lines


def run_trials(
    jobs: list[dict], runner, model_files: dict, backbone: str, signature: dict
) -> list[dict]:
    """Runs the trials with ``runner`` (``drake_hiergrasp.jobs``): each job with its
    ``result``; a trial whose worker died on every attempt is a failed trial with the
    reason, never missing."""
    from drake_hiergrasp.jobs import Job, run_jobs
    from drake_hiergrasp.trials import TrialResult

    outcomes = run_jobs(
        [Job(job_id(j), j) for j in jobs],
        trial_job,
        runner,
        setup=trial_worker,
        shared=(model_files, backbone),
        signature=signature,
        desc="trials",
    )
    results = []
    for j in jobs:
        o = outcomes[job_id(j)]
        if o.ok:
            res = o.result
        else:
            reason = f"trial not run to the end: {o.error.splitlines()[0]}"
            res = TrialResult(j["object"], j["method"], False, reason).as_dict()
        results.append(j | {"result": res, "worker": {"host": o.host, "pid": o.pid}})
    return results


def jobs_from_dataset(
    dataset: str, per_object: int, html_dir: Path, methods=None, object_set: str = "novel"
) -> list[dict]:
    """The trials of the ``novel`` records of ``dataset`` (objects of ``object_set``): the
    first ``per_object`` poses of each object, by each method."""
    import dataclasses

    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.scene.objects import load_object_set
    from drake_hiergrasp.trials import TRIAL_METHODS, placed_object

    specs = load_object_set(object_set)
    jobs = []
    seen = defaultdict(int)
    with GraspDataset.open(dataset) as ds:
        for i in ds.select(split="novel"):
            r = ds[i]
            k = seen[r.object_name]
            if k >= per_object:
                continue
            seen[r.object_name] += 1
            pose = dataclasses.asdict(placed_object(specs[r.object_name], r.X_WO))
            for method in methods or TRIAL_METHODS:
                job = {
                    "dataset": dataset,
                    "object": r.object_name,
                    "type": specs[r.object_name].grasp_type,
                    "trial": k,
                    "record": r.record_id,
                    "method": method,
                    "pose": pose,
                }
                if object_set != "novel":
                    job["object_set"] = object_set
                if k == 0 and method == "hier-feat":
                    job["html"] = str(html_dir / f"{r.object_name}.html")
                jobs.append(job)
    return jobs


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Runs Table III (or ``--oracle``, ``--validation``) with command-line arguments
    ``argv`` (default: the process's)."""
    from drake_hiergrasp.robot.r2 import HAND_CONTACTS
    from drake_hiergrasp.scene.scenario import CONTACT_MODELS

    argv = argv_or_sys(argv)
    p = parser(__doc__, prog)
    add_runner_options(p, workers=2)
    p.add_argument("--trials-per-object", type=int, default=5)
    p.add_argument("--objects", nargs="*", default=None, help="only these novel objects")
    p.add_argument(
        "--methods", nargs="*", default=None, help="only these methods (hier-feat, point-cloud)"
    )
    p.add_argument(
        "--max-time",
        type=float,
        default=None,
        help="simulated seconds before a trial is called off (default: TrialConfig's)",
    )
    p.add_argument(
        "--hand-from-tips",
        type=float,
        default=None,
        help="hier-feat's arm target: 0 the conv-4 features' hand-frame vote (the design's), "
        "1 the hand placed from the predicted tips; between, a blend (default: "
        "TrialConfig's)",
    )
    p.add_argument(
        "--contact-model",
        choices=CONTACT_MODELS,
        default=None,
        help="the plant's contact model (default: the scenario's, hydroelastic with a "
        "point fallback)",
    )
    p.add_argument(
        "--hand-contact",
        choices=HAND_CONTACTS,
        default=None,
        help="how R2's hand touches (default: TrialConfig's, 'pinch': the thumb's and the "
        "index's last two phalanges hydroelastic, the rest point contact)",
    )
    p.add_argument("--models-dir", type=Path, default=Path("data/models"))
    p.add_argument("--html-dir", type=Path, default=Path("results/grasp_trials"))
    p.add_argument(
        "--oracle",
        action="store_true",
        help="diagnosis: the demonstrations' own targets in place of any generator "
        "(writes grasp_trials_oracle.*)",
    )
    p.add_argument(
        "--validation",
        action="store_true",
        help="a check on other poses: 3 new random poses per novel object (seed "
        f"{VALIDATION_SEED}, generated into {VALIDATION_POSES} if missing); writes "
        "grasp_trials_validation.*",
    )
    p.add_argument(
        "--development",
        action="store_true",
        help="a development check on more poses: 5 random poses per novel object (seed "
        f"{DEVELOPMENT_SEED}, generated into {DEVELOPMENT_POSES} if missing); writes "
        "grasp_trials_development.*",
    )
    p.add_argument(
        "--test",
        action="store_true",
        help="report Table III on the test poses: 5 random poses per novel object for each "
        f"test seed ({', '.join(map(str, TEST_SEEDS))}; generated into "
        "data/novel_test_poses_<seed>.h5 if missing); writes grasp_trials_test.*",
    )
    p.add_argument(
        "--generated",
        action="store_true",
        help=f"a test on {GENERATED_PER_OBJECT} random poses (seed {GENERATED_SEED}) of each "
        f"of the 20 generated test objects (models/objects/{GENERATED_SET}.yaml, "
        "drake_hiergrasp.scene.generated); writes grasp_trials_generated.*",
    )
    p.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="with --test: these pose seeds in place of the test seeds (never a development "
        f"seed: {', '.join(map(str, DEVELOPMENT_SEEDS))})",
    )
    args = p.parse_args(argv)
    if sum((args.oracle, args.validation, args.development, args.test, args.generated)) > 1:
        p.error(
            "--oracle, --validation, --development, --test and --generated are different "
            "runs: give one"
        )
    if args.seeds and not args.test:
        p.error("--seeds goes with --test")
    seeds = tuple(args.seeds or TEST_SEEDS) if args.test else ()
    if set(seeds) & set(DEVELOPMENT_SEEDS):
        p.error(
            f"seeds {sorted(set(seeds) & set(DEVELOPMENT_SEEDS))} are development seeds "
            "(looked at while choosing settings); test on others"
        )
    import hashlib

    import torch

    from drake_hiergrasp.perception.backbones import make_backbone

    flag = (
        "oracle"
        if args.oracle
        else "validation"
        if args.validation
        else "development"
        if args.development
        else "test"
        if args.test
        else "generated"
        if args.generated
        else ""
    )
    stem = "grasp_trials" + (f"_{flag}" if flag else "")
    runner = runner_from_args(args, args.out / f"{stem}.jsonl")
    torch.set_num_threads(2)
    args.models_dir.mkdir(parents=True, exist_ok=True)
    args.html_dir.mkdir(parents=True, exist_ok=True)
    net = make_backbone(args.backbone)
    t0 = time.perf_counter()
    for t in ("cylinder", "cuboid"):
        trained_model(args.dataset, t, args.models_dir, net)
    learn_s = time.perf_counter() - t0
    methods = ("oracle",) if args.oracle else args.methods
    poses = args.dataset
    if args.validation:
        poses = str(validation_poses(VALIDATION_POSES))
        args.trials_per_object = 3
    if args.development:
        poses = str(novel_poses(DEVELOPMENT_SEED, 5, DEVELOPMENT_POSES))
        args.trials_per_object = 5
    object_set = GENERATED_SET if args.generated else "novel"
    if args.generated:
        args.trials_per_object = GENERATED_PER_OBJECT
        path = Path(f"data/{GENERATED_SET}_poses_{GENERATED_SEED}.h5")
        poses = str(novel_poses(GENERATED_SEED, GENERATED_PER_OBJECT, path, GENERATED_SET))
    if args.test:
        args.trials_per_object = 5
        jobs, poses = [], [str(test_poses(seed)) for seed in seeds]
        for seed, path in zip(seeds, poses):
            for j in jobs_from_dataset(path, 5, args.html_dir / f"seed_{seed}", methods):
                jobs.append(j | {"seed": seed})
    else:
        jobs = jobs_from_dataset(poses, args.trials_per_object, args.html_dir, methods, object_set)
    if args.objects is not None:
        jobs = [j for j in jobs if j["object"] in args.objects]
    for j in jobs:
        j["max_time"] = args.max_time
        j["hand_from_tips"] = args.hand_from_tips
        j["contact_model"] = args.contact_model
        j["hand_contact"] = args.hand_contact
    model_files = {t: (args.models_dir / f"{t}.npz").read_bytes() for t in ("cylinder", "cuboid")}
    signature = {
        "experiment": stem,
        "poses": poses,
        "models": {t: hashlib.sha256(b).hexdigest()[:16] for t, b in model_files.items()},
        "backbone": args.backbone,
        "max_time": args.max_time,
        "hand_from_tips": args.hand_from_tips,
        "contact_model": args.contact_model,
        "hand_contact": args.hand_contact,
    }
    t1 = time.perf_counter()
    results = run_trials(jobs, runner, model_files, args.backbone, signature)
    trials_s = time.perf_counter() - t1
    results.sort(key=lambda j: (j["type"], j["object"], j["method"], j["trial"]))

    rtf = [j["result"]["realtime_factor"] for j in results if j["result"]["sim_time"] > 1]
    n = args.trials_per_object
    summary = summarize(results)
    methods = summary.pop("methods")
    objects = summary["objects"]
    result = {
        "trials": n,
        **summary,
        "realtime_factor": {
            "median": float(sorted(rtf)[len(rtf) // 2]) if rtf else None,
            "min": min(rtf) if rtf else None,
        },
        "learning_s": learn_s,
        "trials_s": trials_s,
        "workers": args.workers,
        "ran_on": runner.where,
        "paper": PAPER,
        "development_seeds": list(DEVELOPMENT_SEEDS),
        "failure_table": failure_table(results),
    }
    if args.test:
        per_seed = {seed: summarize([j for j in results if j["seed"] == seed]) for seed in seeds}
        rates = {m: [per_seed[seed]["success_rate"].get(m, 0.0) for seed in seeds] for m in methods}
        result |= {
            "seeds": list(seeds),
            # The mean over the seeds (each seed has the same number of trials).
            "success_rate": {m: float(np.mean(v)) for m, v in rates.items()},
            "success_rate_spread": {
                m: {"min": min(v), "max": max(v), "std": float(np.std(v))} for m, v in rates.items()
            },
            "per_seed": {str(seed): per_seed[seed] for seed in seeds},
        }
        n = 5 * len(seeds)
    result["trial_results"] = results
    rtf_all = result["realtime_factor"]
    lines = [
        "| object | type | " + " | ".join(methods) + " |",
        "|---|---|" + "---|" * len(methods),
    ]
    types = {j["object"]: j["type"] for j in results}
    for o in sorted(objects, key=lambda o: (types[o], o)):
        cells = " | ".join(f"{objects[o].get(m, 0)}/{n}" for m in methods)
        lines.append(f"| {o} | {types[o]} | {cells} |")
    for t, v in sorted(result["success_rate_by_type"].items()):
        cells = " | ".join(
            f"**{100 * v[m]:.0f} %**"
            + (f" (paper {100 * PAPER[m][t]:.0f} %)" if m in PAPER else "")
            for m in methods
        )
        lines.append(f"| **{t}s** | | {cells} |")
    sr = result["success_rate"]
    lines.append("| **all** | | " + " | ".join(f"**{100 * sr[m]:.0f} %**" for m in methods) + " |")
    md = "\n".join(
        [
            "# Diagnosis: the grasp trials with the demonstrations' own targets"
            if args.oracle
            else "# Development check: the grasp trials at 3 other random poses per object "
            f"(seed {VALIDATION_SEED}, a development seed: settings were chosen on it too)"
            if args.validation
            else "# Development check: the grasp trials at 5 other random poses per object "
            f"(seed {DEVELOPMENT_SEED}, a development seed)"
            if args.development
            else "# Table III on the test poses: simulated grasp trials on novel objects"
            if args.test
            else f"# Test: the grasp trials on the 20 generated novel objects "
            f"({GENERATED_PER_OBJECT} random poses each, seed {GENERATED_SEED})"
            if args.generated
            else "# Table III on the development poses (the dataset's own novel poses, "
            "which the controller's defaults were chosen on)",
            "",
            *(_seed_lines(result, methods) if args.test else []),
            *lines,
            "",
        ]
        + [
            "Failure reasons: "
            + "; ".join(f"{m}: {dict(v)}" for m, v in result["failure_reasons"].items()),
            "",
            *failure_lines(result["failure_table"]),
            "",
            "Realtime factor per trial (perception excluded): "
            + (
                f"median {rtf_all['median']:.2f}, min {rtf_all['min']:.2f}. "
                if rtf
                else "- (no trial simulated more than 1 s). "
            )
            + f"Trials took {trials_s / 60:.1f} min on {runner.where} "
            f"(+ {learn_s / 60:.1f} min learning the two models).",
        ]
    )
    write(args, stem, result, md, command("grasp_trials", argv, prog))
    return 0


def _seed_lines(result: dict, methods: list[str]) -> list[str]:
    """The test run's success rates per pose seed, their mean and spread."""
    seeds = result["seeds"]
    lines = [
        f"Pose seeds {', '.join(map(str, seeds))} (test; development seeds "
        f"{', '.join(map(str, result['development_seeds']))} are never reported here), "
        "5 poses per novel object each, the same poses for every method.",
        "",
        "| method | " + " | ".join(f"seed {s}" for s in seeds) + " | mean | spread (min-max) |",
        "|---|" + "---|" * (len(seeds) + 2),
    ]
    for m in methods:
        per = [result["per_seed"][str(s)]["success_rate"].get(m, 0.0) for s in seeds]
        spread = result["success_rate_spread"][m]
        lines.append(
            f"| {m} | "
            + " | ".join(f"{100 * r:.0f} %" for r in per)
            + f" | **{100 * result['success_rate'][m]:.1f} %** | "
            f"{100 * spread['min']:.0f}-{100 * spread['max']:.0f} % |"
        )
    return [*lines, "", "Successes per object over all test seeds:", ""]


if __name__ == "__main__":
    main()
