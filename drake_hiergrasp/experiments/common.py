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
        "--out", type=Path, default=RESULTS, help=f"results folder (default: ./{RESULTS})"
    )
    return p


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
    from drake_hiergrasp.features.learning import FeatureConfig
    from drake_hiergrasp.perception.backbones import make_backbone

    torch.set_num_threads(2)
    ds = GraspDataset.open(args.dataset)
    return Evaluator(ds, make_backbone(args.backbone), FeatureConfig(locate_at=args.locate_at))


def write(args: argparse.Namespace, stem: str, result: dict, markdown: str, cmd: str) -> None:
    """Writes ``<stem>.json`` and ``<stem>.md`` to ``args.out`` (with the command that
    reproduces them, the commit, the machine and the date)."""
    import torch

    args.out.mkdir(parents=True, exist_ok=True)
    result = result | {
        "command": cmd,
        "commit": result.get("commit") or commit(),
        "machine": platform.processor() or platform.machine(),
        "torch_threads": torch.get_num_threads(),
        "date": time.strftime("%Y-%m-%d"),
    }
    (args.out / f"{stem}.json").write_text(json.dumps(result, indent=1) + "\n")
    (args.out / f"{stem}.md").write_text(f"<!-- reproduce: {cmd} -->\n\n{markdown}\n")
    print(markdown)
    print(f"wrote {args.out / stem}.json and .md")
