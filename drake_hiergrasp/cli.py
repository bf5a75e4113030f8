"""The ``hiergrasp`` command.

Every failure a user can act on prints one line (what is wrong, what to do) and exits 2;
exit 1 is kept for a grasp trial that ran and failed, 130 for Ctrl-C; ``--debug`` shows
the traceback instead.
"""

from __future__ import annotations

import datetime
import sys
import traceback
from pathlib import Path

import click
import numpy as np

from drake_hiergrasp.errors import FrameError, HiergraspError, UsageError

USER_ERRORS = (
    HiergraspError,
    FileNotFoundError,
    FileExistsError,
    NotADirectoryError,
    IsADirectoryError,
    PermissionError,
    ValueError,
)
"""Errors printed as one line with exit status 2 (a usage or input problem; 1 is kept for
a grasp that was tried and failed). ``HiergraspError`` is the project's own type (see
``drake_hiergrasp.errors``); the others are what the standard library raises for paths."""


class Finite(click.ParamType):
    """A float option that must be finite (click's FLOAT accepts 'nan' and 'inf')."""

    name = "number"

    def __init__(self, lo: float | None = None, lo_open: bool = False, hi: float | None = None):
        self.lo, self.lo_open, self.hi = lo, lo_open, hi

    def convert(self, value, param, ctx):
        v = click.FLOAT.convert(value, param, ctx)
        if not np.isfinite(v):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
            self.fail(f"{v:g} must be {'>' if self.lo_open else '>='} {self.lo:g}", param, ctx)
        if self.hi is not None and v > self.hi:
            self.fail(f"{v:g} must be <= {self.hi:g}", param, ctx)
        return v


DEFAULT_DATASET = Path("data") / "r2_grasps.h5"
DEFAULT_SMALL_DATASET = Path("data") / "r2_grasps_small.h5"
DEFAULT_DEMO_DATASET = Path("data") / "r2_grasps_demo.h5"


def out_option(stem: str):
    """--out: an output folder, by default a new timestamped one under results/."""
    return click.option(
        "--out",
        type=click.Path(path_type=Path),
        default=None,
        help=f"Output folder (default: a new results/{stem}-<time> folder).",
    )


model_option = click.option(
    "--model",
    "model_path",
    type=click.Path(path_type=Path),
    required=True,
    help="A trained model (.npz, 'hiergrasp train') of the object's grasp type.",
)
force_option = click.option("--force", is_flag=True, help="Allow writing into a non-empty --out.")
dataset_option = click.option(
    "--dataset",
    "dataset_path",
    type=click.Path(path_type=Path),
    default=DEFAULT_DATASET,
    show_default=True,
)


def _fresh_dir(out: Path | None, stem: str, force: bool) -> Path:
    """``out`` (refusing to reuse a non-empty one without --force), or a new timestamped
    folder under ``results/``, so nothing a user saved is overwritten."""
    if out is not None and out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} is a file; give a folder (new or empty) for the output")
    if out is None:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        out = Path("results") / f"{stem}-{stamp}"
        i = 1
        while out.exists():
            out = Path("results") / f"{stem}-{stamp}-{i}"
            i += 1
    elif out.exists() and any(out.iterdir()) and not force:
        raise FileExistsError(
            f"output folder {out} exists and is not empty; "
            "pass --force to overwrite it or choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    return out


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--debug", is_flag=True, help="Show full tracebacks on errors.")
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """Grasp pre-shaping for Robonaut-2 with hierarchical CNN features (Ku et al. 2017)."""
    ctx.obj = {"debug": debug}


@cli.command()
@click.option(
    "--scenario",
    "scenario_name",
    default="default",
    show_default=True,
    help="Scenario name (models/scenarios/NAME.scenario.yaml) or a YAML path.",
)
@click.option(
    "--set",
    "overrides",
    default=None,
    help="YAML text merged on top of the scenario, e.g. '{table: {height_below_camera: 0.65}}'.",
)
@out_option("render")
@force_option
@click.option(
    "--meshcat/--no-meshcat",
    default=True,
    show_default=True,
    help="Also save the scene as standalone meshcat HTML.",
)
def render(
    scenario_name: str, overrides: str | None, out: Path | None, force: bool, meshcat: bool
) -> None:
    """Render a scenario: head-camera color and depth, an overview, meshcat HTML."""
    from drake_hiergrasp.scene.scenario import load_scenario
    from drake_hiergrasp.sensing.views import render_scenario

    scenario = load_scenario(scenario_name, text=overrides)
    out = _fresh_dir(out, "render", force)
    views = render_scenario(scenario, out, meshcat=meshcat)
    click.echo(
        f"rendered scenario '{scenario_name}' "
        f"(head camera color+depth in {1000 * views.render_seconds:.0f} ms):"
    )
    for path in views.files.values():
        click.echo(f"  {path}")
    click.echo(f"output folder: {out.resolve()}")


@cli.command()
@out_option("demo")
@force_option
@click.option(
    "--dataset",
    "dataset_path",
    type=click.Path(path_type=Path),
    default=DEFAULT_DEMO_DATASET,
    show_default=True,
    help="The demo's dataset: built there when missing (12 objects x 5 records, 4 clutter, "
    "2 novel), else reused as it is.",
)
@click.pass_context
def demo(ctx: click.Context, out: Path | None, force: bool, dataset_path: Path) -> None:
    """The main job on the built-in default: builds (or reuses) the demo dataset, learns a
    hier-feat model per grasp type, draws the feature figures, runs one simulated grasp
    trial per type, and writes a report folder (summary.md, figures, meshcat HTML)."""
    from drake_hiergrasp.report import run_demo

    out = _fresh_dir(out, "demo", force)
    ctx.invoke(render, scenario_name="default", overrides=None, out=out, force=True, meshcat=True)
    summary = run_demo(out, dataset_path, echo=click.echo)
    click.echo((out / "summary.md").read_text())
    click.echo(f"demo finished in {summary['seconds'] / 60:.1f} min; the report is in {out}")


@cli.group()
def dataset() -> None:
    """Build or inspect the R2 grasping dataset (HDF5)."""


@dataset.command("build")
@click.option(
    "--small",
    is_flag=True,
    help="A small dataset (4 objects x 3 records, 4 clutter, 2 novel) for tests.",
)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=None,
    help=f"Dataset file (default: {DEFAULT_DATASET}, or {DEFAULT_SMALL_DATASET} with --small).",
)
@click.option("--seed", type=int, default=2017, show_default=True)
@click.option(
    "--paper",
    is_flag=True,
    help="The paper's setting: R2's head camera, exact depth, the original labels (every "
    "realism change off); default file data/r2_grasps_paper.h5.",
)
@click.option("--force", is_flag=True, help="Replace an existing dataset file.")
@click.option(
    "--workers",
    type=click.IntRange(0),
    default=0,
    show_default=True,
    help="Worker processes making the records (0: this process); with --ray the local Ray "
    "runtime's CPUs (0: all).",
)
@click.option("--ray", "use_ray", is_flag=True, help="Make the records as tasks of a local Ray.")
@click.option(
    "--ray-address",
    default=None,
    metavar="auto|HOST:PORT",
    help="Make the records on this Ray cluster (implies --ray).",
)
def dataset_build(
    small: bool,
    out: Path | None,
    seed: int,
    force: bool,
    paper: bool,
    workers: int = 0,
    use_ray: bool = False,
    ray_address: str | None = None,
) -> None:
    """Render scenes and solve demonstrated grasps: 120 single-object records (12 objects
    x 10), 24 cluttered scenes and 50 novel-object scenes. Each record is made from a cold
    IK start, so a build in this process, with --workers, --ray or --ray-address gives the
    same records."""
    from drake_hiergrasp.dataset.generate import (
        DatasetConfig,
        generate,
        small_config,
        without_realism,
    )

    config = small_config(seed) if small else DatasetConfig(seed=seed)
    if paper:
        config = without_realism(config)
    default = DEFAULT_SMALL_DATASET if small else DEFAULT_DATASET
    if paper:
        default = default.with_name(default.stem + "_paper.h5")
    out = out or default
    if out.is_dir():
        raise UsageError(f"--out {out} is a folder; give the dataset file to write (.h5)")
    from drake_hiergrasp.jobs import Runner

    runner = Runner(workers=workers, ray=use_ray or bool(ray_address), ray_address=ray_address)
    summary = generate(config, out, overwrite=force, runner=runner)
    click.echo(
        f"wrote {summary['records']} records to {summary['path']} in "
        f"{summary['seconds']:.0f} s (IK solved on the first try for "
        f"{100 * summary['ik_first_try_rate']:.0f} % of the grasps)"
    )


@cli.group()
def demos() -> None:
    """Real demonstrations: your RGB-D frames and grasps as dataset records."""


@demos.command("import")
@click.argument("folders", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--out", type=click.Path(path_type=Path), required=True, help="Dataset file to write (.h5)."
)
@force_option
def demos_import(folders: tuple[Path, ...], out: Path, force: bool) -> None:
    """Turn demonstration folders into a dataset file that 'hiergrasp train --also' mixes
    with rendered records. Each folder holds color.png, depth.npy (metres), intrinsics.json
    and grasp.json: object_type, object_name and either points_C (hand_frame, thumb_tip and
    index_tip in the camera frame, m) or object (shape, size, X_CO: its pose in the camera
    frame), which the dataset's grasp rule turns into a grasp; an optional mask.png marks
    the object. R2's inverse kinematics solves the hand for every demonstration."""
    from drake_hiergrasp.dataset.demos import import_demos

    path, skipped = import_demos(list(folders), out, overwrite=force)
    for line in skipped:
        click.echo(f"left out: {line}", err=True)
    click.echo(f"wrote {len(folders) - len(skipped)} demonstrations to {path}")


@dataset.command("upgrade")
@click.argument("path", type=click.Path(path_type=Path))
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the upgraded dataset here (default: replace PATH).",
)
def dataset_upgrade(path: Path, out: Path | None) -> None:
    """Seal a dataset written before schema 2 (copy it into a checksummed file), reading
    the old file in a child process with a timeout."""
    from drake_hiergrasp.dataset.store import upgrade_dataset

    click.echo(f"upgraded {path} to schema 2 (sealed): {upgrade_dataset(path, out)}")


@dataset.command("inspect")
@click.argument("path", type=click.Path(path_type=Path), default=DEFAULT_DATASET)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=None,
    help="Folder for the contact sheets (default: a new results/inspect-<time>).",
)
@force_option
def dataset_inspect(path: Path, out: Path | None, force: bool) -> None:
    """Counts per split and object, and contact sheets (PNG) of a dataset's images with
    the demonstrated hand (red), thumb (green) and index (blue) points."""
    from drake_hiergrasp.dataset.inspect import inspect

    out = _fresh_dir(out, "inspect", force)
    summary = inspect(path, out)
    click.echo(summary["table"])
    click.echo(
        f"{summary['records']} records, {summary['size_mb']:.0f} MB; deepest "
        f"penetration {-summary['min_distance_mm']:.1f} mm"
    )
    for f in summary["files"].values():
        click.echo(f"  {f}")


@cli.command()
@dataset_option
@click.option(
    "--type",
    "grasp_type",
    type=click.Choice(["cylinder", "cuboid"]),
    required=True,
    help="Grasp type to learn (one model per type).",
)
@click.option(
    "--method",
    default="hier-feat",
    show_default=True,
    help="A registered learning strategy (features.learning.STRATEGIES): hier-feat, baseline, "
    "indv-filter, conv5-filter, conv5-max, or one of yours.",
)
@click.option("--backbone", default="squeezenet1_1", show_default=True)
@click.option(
    "--weights",
    type=click.Path(path_type=Path),
    default=None,
    help="Weights file (AlexNet: a torchvision-format state_dict).",
)
@click.option(
    "--locate-at",
    default="image",
    show_default=True,
    help="Where features' paths end: 'image' or an early layer (e.g. fire3).",
)
@click.option(
    "--parent-unit",
    type=click.Choice(["consensus", "max"]),
    default="consensus",
    show_default=True,
    help="Where the model's paths start when it predicts (FeatureConfig.parent_unit): "
    "where its conv-5 filters agree, or the parent filter's max (the paper's).",
)
@click.option("--exclude", default=None, help="Leave this object's records out.")
@click.option(
    "--out", type=click.Path(path_type=Path), required=True, help="Model file to write (.npz)."
)
@click.option("--force", is_flag=True, help="Replace an existing model file.")
@click.option(
    "--also",
    "also",
    type=click.Path(path_type=Path),
    multiple=True,
    help="Another dataset whose records of this type join the training set (for example "
    "real demonstrations from 'hiergrasp demos import').",
)
def train(
    dataset_path: Path,
    grasp_type: str,
    method: str,
    backbone: str,
    weights: Path | None,
    locate_at: str,
    parent_unit: str,
    exclude: str | None,
    out: Path,
    force: bool,
    also: tuple[Path, ...] = (),
) -> None:
    """Learn hierarchical features and grasp offsets from the single-object records of
    one grasp type."""
    import torch
    from tqdm import tqdm

    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.learning import FeatureLearner
    from drake_hiergrasp.features.model import FeatureConfig
    from drake_hiergrasp.features.model_io import save_model
    from drake_hiergrasp.perception.backbones import make_backbone

    if out.exists() and not force:
        raise FileExistsError(f"model file {out} exists; pass --force to replace it")
    if out.exists() and out.is_dir():
        raise UsageError(f"--out {out} is a folder; give the model file to write (.npz)")
    torch.set_num_threads(2)
    net = make_backbone(backbone, weights=weights)
    if locate_at != "image" and locate_at not in net.stage_names:
        raise UsageError(
            f"--locate-at {locate_at!r} is not a layer of {backbone}; use 'image' or one of "
            f"{', '.join(net.stage_names)}"
        )
    with GraspDataset.open(dataset_path) as ds:
        if exclude is not None and exclude not in ds.objects(split="single"):
            names = ", ".join(ds.objects(split="single", grasp_type=grasp_type))
            raise UsageError(
                f"--exclude {exclude!r}: no such object among {dataset_path}'s single-object "
                f"records (its {grasp_type}s: {names})"
            )
        idx = ds.select(grasp_type=grasp_type, split="single", exclude_object=exclude)
        records = [ds[i] for i in idx]
    for extra in also:
        with GraspDataset.open(extra) as ds:
            records += [ds[i] for i in ds.select(grasp_type=grasp_type, split="single")]
    learner = FeatureLearner(net, FeatureConfig(locate_at=locate_at, parent_unit=parent_unit))
    model = learner.learn(
        records, method, progress=lambda r: tqdm(r, desc="perceiving", unit="record")
    )
    path = save_model(model, out, overwrite=force)
    kept = {e: len(m.features) for e, m in model.effectors.items()}
    click.echo(
        f"learned a {method} model for {grasp_type}s from {len(records)} records "
        f"(features kept: {kept}); wrote {path}"
    )


@cli.command(
    context_settings={
        "ignore_unknown_options": True,
        "allow_interspersed_args": False,
        "help_option_names": [],
    },
    add_help_option=False,
)
@click.argument("what", required=False)
@click.argument("args", nargs=-1, type=click.UNPROCESSED)
@click.pass_context
def evaluate(ctx: click.Context, what: str | None, args: tuple[str, ...]) -> None:
    """Run an experiment: 'cv' (Table I), 'compare' (Table II), 'trials' (Table III),
    'cuboid-errors', 'layer-mapping', 'real-frames', 'real-frames-ablation', 'real-frames-draws',
    'cuboid-ablation'. Options after
    the name go to the experiment ('hiergrasp evaluate cv --help' lists them); results go
    to experiments/results/ of the working directory unless --out says otherwise."""
    from drake_hiergrasp import experiments

    if what is None or what in ("-h", "--help"):
        click.echo(ctx.get_help())
        click.echo("\nExperiments:")
        for name, module in experiments.EXPERIMENTS.items():
            click.echo(f"  {name:22s} drake_hiergrasp.experiments.{module}")
        return
    if experiments.module_name(what) is None:
        raise UsageError(
            f"no experiment {what!r}; choose one of {', '.join(experiments.EXPERIMENTS)}"
        )
    try:
        rc = experiments.run(what, list(args))
    except SystemExit as e:  # argparse: --help (0) or a bad option (2, already printed)
        rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
    ctx.exit(rc)


@cli.command()
@model_option
@click.option(
    "--object",
    "object_name",
    default="tumbler",
    show_default=True,
    help="Object name in --object-set.",
)
@click.option("--object-set", default="novel", show_default=True)
@click.option(
    "--xy",
    nargs=2,
    type=Finite(),
    default=(0.58, 0.20),
    show_default=True,
    help="Object position on the table, world x y (m).",
)
@click.option("--yaw", type=Finite(), default=0.0, show_default=True, help="Object yaw (deg).")
@click.option(
    "--method",
    default="hier-feat",
    show_default=True,
    help="A registered grasp generator (drake_hiergrasp.grasping): hier-feat, point-cloud, "
    "or one of yours.",
)
@click.option(
    "--hand-contact",
    type=click.Choice(["hydroelastic", "pinch", "point"]),
    default="pinch",
    show_default=True,
    help="How R2's hand touches (TrialConfig.hand_contact): 'pinch' keeps the thumb's and "
    "index's last two phalanges hydroelastic, 'point' simulates fastest.",
)
@out_option("trial")
@force_option
@click.option(
    "--meshcat",
    "live",
    is_flag=True,
    help="Also serve live meshcat while the trial runs (localhost).",
)
@click.pass_context
def trial(
    ctx, model_path, object_name, object_set, xy, yaw, method, hand_contact, out, force, live
) -> None:
    """Simulate one grasp trial: perceive, pre-shape, close, lift; writes trial.json and a
    meshcat HTML recording you can play back in a browser. Exit code 0: the object was
    lifted and held; 1: the grasp failed (the reason is printed)."""
    import json

    import torch

    from drake_hiergrasp.features.model_io import load_model
    from drake_hiergrasp.grasping import grasp_generator_names
    from drake_hiergrasp.scene.objects import load_object_set
    from drake_hiergrasp.scene.scenario import PlacedObject
    from drake_hiergrasp.trials import TrialConfig, run_trial

    torch.set_num_threads(2)
    if method not in grasp_generator_names():
        raise UsageError(
            f"--method {method}: no such grasp generator; choose from "
            f"{', '.join(grasp_generator_names())} (or register one with "
            "drake_hiergrasp.grasping.register_grasp_generator)"
        )
    model = load_model(model_path)
    specs = load_object_set(object_set)
    if object_name not in specs:
        raise ValueError(
            f"no object '{object_name}' in object set '{object_set}' "
            f"(it has: {', '.join(sorted(specs))})"
        )
    if specs[object_name].grasp_type != model.object_type:
        raise ValueError(
            f"{model_path} was trained on {model.object_type}s and '{object_name}' is a "
            f"{specs[object_name].grasp_type}; use a {specs[object_name].grasp_type} model"
        )
    _check_on_table(xy)
    out = _fresh_dir(out, "trial", force)
    cfg = TrialConfig(
        object_name=object_name,
        object_set=object_set,
        pose=PlacedObject(name=object_name, xy=list(xy), yaw_deg=yaw),
        method=method,
        meshcat=live,
        html=str(out / "trial.html"),
        hand_contact=hand_contact,
    )
    res = run_trial(cfg, model)
    (out / "trial.json").write_text(json.dumps(res.as_dict(), indent=1) + "\n")
    verdict = "success" if res.success else f"failure ({res.reason})"
    click.echo(
        f"{method} on {object_name}: {verdict}; lifted {100 * res.lift:.1f} cm, "
        f"realtime factor {res.realtime_factor:.2f}; wrote {out}/trial.json and trial.html"
    )
    if not res.success:
        ctx.exit(1)


def _check_on_table(xy) -> None:
    """``UsageError`` when ``xy`` (world, m) is off the default scenario's table top: such a
    trial could only drop the object, it would not test a grasp."""
    from drake_hiergrasp.scene.scenario import load_scenario

    table = load_scenario("default").table
    lo = np.array(table.center_xy) - np.array(table.size[:2]) / 2
    hi = np.array(table.center_xy) + np.array(table.size[:2]) / 2
    if not ((lo <= np.asarray(xy)).all() and (np.asarray(xy) <= hi).all()):
        raise UsageError(
            f"--xy {xy[0]:g} {xy[1]:g} is off the table (x {lo[0]:.2f} .. {hi[0]:.2f}, "
            f"y {lo[1]:.2f} .. {hi[1]:.2f} m); R2 reaches objects in "
            f"x {table.working_area[0]:g} .. {table.working_area[1]:g}, "
            f"y {table.working_area[2]:g} .. {table.working_area[3]:g}"
        )


def _points_json(prediction, X_WC) -> dict:
    W = prediction.points_W(X_WC)
    return {
        "points_C": {k: v.tolist() for k, v in prediction.points_C.items()},
        "points_W": {k: v.tolist() for k, v in W.items()},
        "votes": {
            e: [
                {
                    "feature": list(map(int, v.feature)),
                    "response": float(v.response),
                    "p_C": v.p_C.tolist(),
                    "p_W": X_WC.multiply(v.p_C).tolist(),
                    "votes_C": v.votes_C.tolist(),
                }
                for v in vs
            ]
            for e, vs in prediction.votes.items()
        },
    }


def _numbers(text: str | None, n: int, option: str) -> tuple[float, ...] | None:
    """'u,v' style option text as n finite numbers (None when not given)."""
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        values = ()
    if len(values) != n or not all(np.isfinite(values)):
        raise click.BadParameter(
            f"expected {n} comma-separated numbers, got '{text}'", param_hint=option
        )
    return values


def _read_mask(path: Path, label: int | None) -> np.ndarray:
    import cv2

    if not path.is_file():
        raise FrameError(f"mask file {path} does not exist")
    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise FrameError(f"cannot read mask image {path}: not a PNG image, or damaged")
    if m.ndim == 3:
        m = m[..., 0]
    out = m == label if label is not None else m > 0
    if not out.any():
        what = f"label {label}" if label is not None else "non-zero pixel"
        raise FrameError(f"mask {path} has no {what}; give the object's pixels")
    return out


@cli.command()
@click.option(
    "--model",
    "model_paths",
    type=click.Path(path_type=Path),
    multiple=True,
    required=True,
    help="A trained model (.npz, 'hiergrasp train'); give one per grasp type "
    "(--model cuboid.npz --model cylinder.npz) to let the conv-5 features pick the type.",
)
@click.option(
    "--color", type=click.Path(path_type=Path), required=True, help="Color image (PNG or JPEG)."
)
@click.option(
    "--depth",
    type=click.Path(path_type=Path),
    required=True,
    help="Depth: .npy in metres, or a 16-bit PNG with --depth-scale.",
)
@click.option(
    "--depth-scale",
    type=Finite(0, lo_open=True),
    default=None,
    help="Depth units per metre (1000: millimetres, 5000: TUM RGB-D).",
)
@click.option(
    "--intrinsics",
    type=click.Path(path_type=Path),
    default=None,
    help="JSON with fx, fy, cx, cy (or K); or give --fx --fy --cx --cy.",
)
@click.option("--fx", type=Finite(0, lo_open=True), default=None)
@click.option("--fy", type=Finite(0, lo_open=True), default=None)
@click.option("--cx", type=Finite(), default=None)
@click.option("--cy", type=Finite(), default=None)
@click.option(
    "--pose",
    type=click.Path(path_type=Path),
    default=None,
    help="Camera pose X_WC: JSON {X_WC: 4x4}, .npy 4x4 or a .tf file "
    "(default: the camera frame is the world).",
)
@click.option("--at", "at_text", default=None, help="Grasp the object at this pixel: 'u,v'.")
@click.option(
    "--roi", "roi_text", default=None, help="Grasp the object in this box: 'u0,v0,u1,v1' (pixels)."
)
@click.option(
    "--mask",
    "mask_path",
    type=click.Path(path_type=Path),
    default=None,
    help="Grasp the object in this mask image (non-zero pixels, or --mask-label).",
)
@click.option("--mask-label", type=int, default=None, help="The object's value in --mask.")
@click.option(
    "--min-plane-fraction",
    type=Finite(0, lo_open=True, hi=1),
    default=None,
    help="Fraction of the depth points a candidate table plane must hold (default: the model's).",
)
@click.option(
    "--contact/--no-contact",
    default=False,
    help="Slide the grasp along its thumb-index line onto the object's observed surface; "
    "--no-contact (default): the grasp as the features voted and the anchoring placed it.",
)
@click.option(
    "--anchor/--no-anchor",
    default=True,
    help="Move the voted points onto the object's observed extent as the model learned "
    "(features.anchoring; default, for models that learned it); --no-anchor: the vote.",
)
@out_option("predict")
@force_option
@click.pass_context
def predict(
    ctx,
    model_paths,
    color,
    depth,
    depth_scale,
    intrinsics,
    fx,
    fy,
    cx,
    cy,
    pose,
    at_text,
    roi_text,
    mask_path,
    mask_label,
    min_plane_fraction,
    contact,
    anchor,
    out,
    force,
):
    """Grasp points for one RGB-D frame given as files: grasp.json (the chosen object and
    grasp type with the scores compared, camera and world frames, per-feature votes) and
    grasp.png (the points drawn on the image). Without --at/--roi/--mask the features
    choose the object; exits 1 when no grasp was found (grasp.json says why)."""
    import dataclasses
    import json

    import torch

    from drake_hiergrasp.features.contact import ContactConfig
    from drake_hiergrasp.features.model_io import load_model
    from drake_hiergrasp.features.selection import grasp_in_scene
    from drake_hiergrasp.figures import save_prediction
    from drake_hiergrasp.perception.backbones import make_backbone
    from drake_hiergrasp.perception.segmentation import Target
    from drake_hiergrasp.sensing.files import intrinsics as make_K
    from drake_hiergrasp.sensing.files import load_frame

    K = None
    given = [v is not None for v in (fx, fy, cx, cy)]
    if any(given) and not all(given):
        raise FrameError("give all four of --fx --fy --cx --cy, or an --intrinsics file")
    if all(given):
        K = make_K(fx, fy, cx, cy)
    at = _numbers(at_text, 2, "--at")
    roi = _numbers(roi_text, 4, "--roi")
    if sum(x is not None for x in (at, roi, mask_path)) > 1:
        raise click.UsageError("give at most one of --at, --roi and --mask")
    torch.set_num_threads(2)
    models = [load_model(p) for p in model_paths]
    if not anchor:
        models = [dataclasses.replace(m, anchors=None) for m in models]
    if min_plane_fraction is not None:
        for m in models:
            seg = dataclasses.replace(
                m.perception.segmentation, min_plane_fraction=min_plane_fraction
            )
            m.perception = dataclasses.replace(m.perception, segmentation=seg)
    frame = load_frame(color, depth, K, intrinsics, depth_scale, pose)
    target = None
    if at is not None:
        target = Target(at=at)
    elif roi is not None:
        target = Target(roi=roi)
    elif mask_path is not None:
        target = Target(mask=_read_mask(mask_path, mask_label))
    m0 = models[0]
    net = make_backbone(m0.backbone, roles=tuple(m0.roles))
    result = grasp_in_scene(
        models, net, frame, target, contact=ContactConfig() if contact else None
    )
    out = _fresh_dir(out, "predict", force)
    c = result.choice
    data = {
        "models": [str(p) for p in model_paths],
        "object_type": c.object_type,
        "method": result.model.method,
        "target": {"at": at, "roi": roi, "mask": str(mask_path) if mask_path else None},
        "chosen_object": {"index": c.object_index, "box": list(c.boxes[c.object_index])},
        "objects": [{"box": list(b), "conv5_scores": s} for b, s in zip(c.boxes, c.scores)],
        "grasp_found": result.prediction is not None,
        "reason": result.reason,
        "contact_shift_m": result.shift if contact else None,
        "anchor_shift_m": None,
    }
    scores = ", ".join(f"{t} {v:.2f}" for t, v in c.scores[c.object_index].items())
    chose = f"object {c.object_index} of {len(c.boxes)} at box {list(c.boxes[c.object_index])}"
    chose += f" as a {c.object_type} (conv-5 scores: {scores})"
    if result.prediction is None:
        (out / "grasp.json").write_text(json.dumps(data, indent=1) + "\n")
        click.echo(f"chose {chose}; {result.reason}; wrote {out}/grasp.json")
        ctx.exit(1)
    prediction = result.prediction
    if prediction.anchor_shift_C is not None:
        data["anchor_shift_m"] = {k: v.tolist() for k, v in prediction.anchor_shift_C.items()}
    data |= _points_json(prediction, frame.X_WC)
    (out / "grasp.json").write_text(json.dumps(data, indent=1) + "\n")
    save_prediction(
        out / "grasp.png",
        frame.color,
        frame.K,
        prediction,
        f"{result.model.method} {c.object_type} grasp points",
    )
    pts = ", ".join(f"{k} {np.round(v, 3).tolist()}" for k, v in prediction.points_C.items())
    click.echo(
        f"chose {chose}; grasp points (camera frame, m): {pts}; wrote {out}/grasp.json and "
        "grasp.png"
    )


@cli.command()
@dataset_option
@out_option("figures")
@force_option
@click.option(
    "--models-dir",
    type=click.Path(path_type=Path),
    default=None,
    help="Folder with cylinder.npz / cuboid.npz to use (default: learn them).",
)
def figures(dataset_path, out, force, models_dir) -> None:
    """The paper's Figs. 6-9 on our data: feature trees, location maps, grasp points and
    votes on test images, and the clutter comparison with the baseline (PNG)."""
    from drake_hiergrasp.report import write_figures

    out = _fresh_dir(out, "figures", force)
    paths = write_figures(dataset_path, out, models_dir)
    click.echo(f"wrote {len(paths)} figures to {out}")


def main(argv: list[str] | None = None) -> int:
    """Entry point: runs the CLI, turning user errors into one clear line."""
    debug = "--debug" in (argv if argv is not None else sys.argv[1:])
    try:
        rc = cli.main(args=argv, prog_name="hiergrasp", standalone_mode=False)
    except (click.exceptions.Abort, KeyboardInterrupt):
        click.echo("aborted", err=True)
        return 130
    except click.exceptions.UsageError as e:  # bad option values: one line too
        cmd = e.ctx.command_path if e.ctx is not None else "hiergrasp"
        click.echo(f"error: {e.format_message()} (see '{cmd} --help')", err=True)
        return e.exit_code
    except click.ClickException as e:
        e.show()
        return e.exit_code
    except USER_ERRORS as e:
        if debug:
            traceback.print_exc()
        click.echo(f"error: {e}", err=True)
        return 2
    return rc if isinstance(rc, int) else 0


if __name__ == "__main__":
    sys.exit(main())
