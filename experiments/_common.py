"""Shared set-up of the experiment scripts: dataset, backbone, results folder."""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import torch

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.features.evaluation import Evaluator
from drake_hiergrasp.features.model import FeatureConfig
from drake_hiergrasp.features.tracing import LOCATE_BY
from drake_hiergrasp.perception.backbones import make_backbone
from drake_hiergrasp.perception.masked_cnn import CropConfig, PerceptionConfig

RESULTS = Path(__file__).resolve().parent / "results"


def parser(doc: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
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
        default=FeatureConfig.locate_by,
        choices=LOCATE_BY,
        help="where in its gradient map a feature is located (FeatureConfig.locate_by)",
    )
    p.add_argument(
        "--crop-size",
        type=int,
        default=CropConfig.size,
        help="side of the network input in pixels (CropConfig.size; larger: finer features)",
    )
    p.add_argument("--out", type=Path, default=RESULTS)
    return p


def feature_config(args) -> FeatureConfig:
    """The ``FeatureConfig`` of the command line's options."""
    return FeatureConfig(locate_at=args.locate_at, locate_by=args.locate_by)


def perception_config(args) -> PerceptionConfig:
    """The ``PerceptionConfig`` of the command line's options."""
    return PerceptionConfig(crop=CropConfig(size=args.crop_size))


def evaluator(args) -> Evaluator:
    torch.set_num_threads(2)
    ds = GraspDataset.open(args.dataset)
    return Evaluator(
        ds, make_backbone(args.backbone), feature_config(args), perception_config(args)
    )


def write(args, stem: str, result: dict, markdown: str, command: str) -> None:
    """Writes ``<stem>.json`` and ``<stem>.md`` (with the command that reproduces them)."""
    args.out.mkdir(parents=True, exist_ok=True)
    import subprocess

    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=RESULTS
    ).stdout.strip()
    result = result | {
        "command": command,
        "commit": result.get("commit") or head or "unknown",
        "machine": platform.processor() or platform.machine(),
        "torch_threads": torch.get_num_threads(),
        "date": time.strftime("%Y-%m-%d"),
    }
    (args.out / f"{stem}.json").write_text(json.dumps(result, indent=1) + "\n")
    (args.out / f"{stem}.md").write_text(f"<!-- reproduce: {command} -->\n\n{markdown}\n")
    print(markdown)
    print(f"wrote {args.out / stem}.json and .md")
