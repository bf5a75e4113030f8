"""The ``hiergrasp`` command.

Every failure a user can act on prints one line (what is wrong, what to do) and exits
non-zero; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import datetime
import sys
import traceback
from pathlib import Path

import click

from drake_hiergrasp.dataset.store import DatasetError
from drake_hiergrasp.scene.objects import SceneError
from drake_hiergrasp.sensing.rgbd import FrameError

USER_ERRORS = (SceneError, FrameError, DatasetError, FileNotFoundError, FileExistsError, ValueError)


def _fresh_dir(out: Path | None, stem: str, force: bool) -> Path:
    """``out`` (refusing to reuse a non-empty one without --force), or a new timestamped
    folder under ``results/``, so nothing a user saved is overwritten."""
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
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=None,
    help="Output folder (default: a new results/render-<time> folder).",
)
@click.option("--force", is_flag=True, help="Allow writing into a non-empty --out.")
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
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=None,
    help="Output folder (default: a new results/demo-<time> folder).",
)
@click.option("--force", is_flag=True, help="Allow writing into a non-empty --out.")
@click.pass_context
def demo(ctx: click.Context, out: Path | None, force: bool) -> None:
    """The main job on the built-in default scene.

    For now: renders R2's head-camera view (color, depth) of the default scene, an overview
    of the robot at the table and a standalone meshcat HTML, and prints where they are.
    """
    out = _fresh_dir(out, "demo", force)
    ctx.invoke(render, scenario_name="default", overrides=None, out=out, force=True, meshcat=True)


DEFAULT_DATASET = Path("data") / "r2_grasps.h5"
DEFAULT_SMALL_DATASET = Path("data") / "r2_grasps_small.h5"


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
@click.option("--force", is_flag=True, help="Replace an existing dataset file.")
def dataset_build(small: bool, out: Path | None, seed: int, force: bool) -> None:
    """Render scenes and solve demonstrated grasps: 120 single-object records (12 objects
    x 10), 24 cluttered scenes and 50 novel-object scenes."""
    from drake_hiergrasp.dataset.generate import DatasetConfig, generate, small_config

    config = small_config(seed) if small else DatasetConfig(seed=seed)
    out = out or (DEFAULT_SMALL_DATASET if small else DEFAULT_DATASET)
    summary = generate(config, out, overwrite=force)
    click.echo(
        f"wrote {summary['records']} records to {summary['path']} in "
        f"{summary['seconds']:.0f} s (IK solved on the first try for "
        f"{100 * summary['ik_first_try_rate']:.0f} % of the grasps)"
    )


@dataset.command("inspect")
@click.argument("path", type=click.Path(path_type=Path), default=DEFAULT_DATASET)
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=None,
    help="Folder for the contact sheets (default: a new results/inspect-<time>).",
)
@click.option("--force", is_flag=True, help="Allow writing into a non-empty --out.")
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
@click.option(
    "--dataset",
    "dataset_path",
    type=click.Path(path_type=Path),
    default=DEFAULT_DATASET,
    show_default=True,
)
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
    type=click.Choice(["hier-feat", "baseline", "indv-filter", "conv5-filter", "conv5-max"]),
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
@click.option("--exclude", default=None, help="Leave this object's records out.")
@click.option(
    "--out", type=click.Path(path_type=Path), required=True, help="Model file to write (.npz)."
)
@click.option("--force", is_flag=True, help="Replace an existing model file.")
def train(
    dataset_path: Path,
    grasp_type: str,
    method: str,
    backbone: str,
    weights: Path | None,
    locate_at: str,
    exclude: str | None,
    out: Path,
    force: bool,
) -> None:
    """Learn hierarchical features and grasp offsets from the single-object records of
    one grasp type."""
    import torch
    from tqdm import tqdm

    from drake_hiergrasp.dataset.store import GraspDataset
    from drake_hiergrasp.features.learning import FeatureConfig, FeatureLearner
    from drake_hiergrasp.features.model_io import save_model
    from drake_hiergrasp.perception.backbones import make_backbone

    if out.exists() and not force:
        raise FileExistsError(f"model file {out} exists; pass --force to replace it")
    torch.set_num_threads(2)
    net = make_backbone(backbone, weights=weights)
    with GraspDataset.open(dataset_path) as ds:
        idx = ds.select(grasp_type=grasp_type, split="single", exclude_object=exclude)
        records = [ds[i] for i in idx]
    learner = FeatureLearner(net, FeatureConfig(locate_at=locate_at))
    model = learner.learn(
        records, method, progress=lambda r: tqdm(r, desc="perceiving", unit="record")
    )
    path = save_model(model, out, overwrite=force)
    kept = {e: len(m.features) for e, m in model.effectors.items()}
    click.echo(
        f"learned a {method} model for {grasp_type}s from {len(records)} records "
        f"(features kept: {kept}); wrote {path}"
    )


@cli.command()
@click.argument("what", type=click.Choice(["cv", "compare"]))
@click.option(
    "--dataset",
    "dataset_path",
    type=click.Path(path_type=Path),
    default=DEFAULT_DATASET,
    show_default=True,
)
@click.option("--locate-at", default="image", show_default=True)
@click.option(
    "--out", type=click.Path(path_type=Path), default=Path("experiments/results"), show_default=True
)
def evaluate(what: str, dataset_path: Path, locate_at: str, out: Path) -> None:
    """Run the paper's Table I ('cv') or Table II ('compare') experiment."""
    import runpy

    script = {"cv": "cross_validation.py", "compare": "comparison.py"}[what]
    path = Path(__file__).resolve().parents[1] / "experiments" / script
    sys.argv = [
        str(path),
        "--dataset",
        str(dataset_path),
        "--locate-at",
        locate_at,
        "--out",
        str(out),
    ]
    runpy.run_path(str(path), run_name="__main__")


def main(argv: list[str] | None = None) -> int:
    """Entry point: runs the CLI, turning user errors into one clear line."""
    debug = "--debug" in (argv if argv is not None else sys.argv[1:])
    try:
        cli.main(args=argv, prog_name="hiergrasp", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        return 1
    except click.ClickException as e:
        e.show()
        return e.exit_code
    except USER_ERRORS as e:
        if debug:
            traceback.print_exc()
        click.echo(f"error: {e}", err=True)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
