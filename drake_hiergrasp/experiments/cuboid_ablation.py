"""Cuboid precision (issue 13, item 2): features that mark a box's edges and corners.

Reproduce (development renders; build them first, other seeds than the reported 2017):
  .venv/bin/hiergrasp dataset build --paper --seed 31 --out data/dev_paper_s31.h5
  .venv/bin/python experiments/cuboid_ablation.py dev --dataset data/dev_paper_s31.h5 \\
      --variant edge --out dev_results
  (one run per variant, each writes <out>/<dataset stem>__<variant>.json)
then, once, the chosen variant and the paper's default on the reported sets with
experiments/cross_validation.py and experiments/comparison.py (their --locate-by,
--crop-size and --backbone options, --out to a folder), and the table:
  .venv/bin/python experiments/cuboid_ablation.py table --dev dev_results \\
      --reported <folder> ...

Each variant changes one thing against the paper's method (squeezenet1_1 fire7/fire8/fire9,
a 227-pixel crop, features at the gradient-weighted mean of their image gradient):
where a feature is located in its gradient map (``FeatureConfig.locate_by``), the crop's
size (``CropConfig.size``), the conv-3 role's layer, and the backbone. A dev run is
leave-one-object-out cross-validation (Table I) and, with --clutter, hier-feat's clutter
failures (Table II); the variants are screened on development renders only, and only the
chosen one and the default are run on the reported sets.

Writes experiments/results/cuboid_ablation.{json,md} (table).
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import time
from pathlib import Path

import torch

from drake_hiergrasp.dataset.store import GraspDataset
from drake_hiergrasp.experiments.common import RESULTS, argv_or_sys
from drake_hiergrasp.features.evaluation import Evaluator
from drake_hiergrasp.features.model import FeatureConfig
from drake_hiergrasp.perception.backbones import make_backbone
from drake_hiergrasp.perception.masked_cnn import CropConfig, PerceptionConfig

VARIANTS: dict[str, dict] = {
    "paper": {},
    "anchor": {"anchor": True},
    "anchor_any": {"anchor": True, "hand_anchor": "any"},
    "peak": {"locate_by": "peak"},
    "top": {"locate_by": "top"},
    "top20": {"locate_by": "top", "locate_top_fraction": 0.2},
    "edge": {"locate_by": "edge"},
    "edge6": {"locate_by": "edge", "locate_edge_px": 6},
    "corner": {"locate_by": "corner"},
    "outline": {"locate_by": "outline"},
    "crop323": {"crop_size": 323},
    "conv3_fire6": {"roles": ("fire6", "fire8", "fire9")},
    "conv3_fire5": {"roles": ("fire5", "fire8", "fire9")},
    "vgg19": {"backbone": "vgg19"},
    "consensus": {"parent_unit": "consensus"},
    "scene_scale": {"scene_scale": 4.0},
}
"""Each idea as its change to the paper's method (the keys of ``evaluator``)."""

DESCRIPTION = {
    "paper": "the paper's method: gradient-weighted mean, 227 px crop, fire7/8/9",
    "anchor": "voted points moved onto the object's observed extent (features.anchoring)",
    "anchor_any": "as anchor, the hand frame anchored wherever fits the demonstrations best "
    "(hand_anchor=any), not on the tips",
    "peak": "feature at its smoothed gradient's maximum (locate_by=peak)",
    "top": "mean of the strongest 5 % of the gradient pixels (locate_by=top)",
    "top20": "mean of the strongest 20 % of the gradient pixels",
    "edge": "mean over the silhouette and creases only (locate_by=edge, 3 px band)",
    "edge6": "as edge, a 6 px band (locate_edge_px=6)",
    "corner": "mean moved to the nearest corner of the object's footprint (locate_by=corner)",
    "outline": "mean moved to the nearest point of the footprint's outline (locate_by=outline)",
    "crop323": "finer input: a 323 px crop (CropConfig.size)",
    "conv3_fire6": "an earlier conv-3 role: fire6 (roles fire6/fire8/fire9)",
    "conv3_fire5": "an earlier, finer conv-3 role: fire5, stride 8 (fire5/fire8/fire9)",
    "vgg19": "the VGG-19 backbone (its default roles)",
    "consensus": "each path starts at its conv-5 parent's unit weighted by the model's conv-5 "
    "filters' agreement (parent_unit=consensus), not at the parent's max",
    "scene_scale": "a mask of several objects seen at one object's scale: the input enlarged "
    "up to 4x (CropConfig.scene_scale), not always 227 px",
}

NOT_MEASURED = """Ideas of the issue not measured in this ablation (2 shared CPU cores): vgg19
(defined above; a dev run was stopped after 2 of its 12 folds: the first took 86 minutes
behind other work, the second 9.5 alone, where SqueezeNet's whole row takes 2-10), more varied training boxes (needs a dataset generator change), and a soft conv-5 selection for
resolution stability on real frames."""

PAPER_TABLE_I = {
    "cylinder": {"thumb_tip": 0.0163, "index_tip": 0.0150, "hand_frame": 0.0240},
    "cuboid": {"thumb_tip": 0.0100, "index_tip": 0.0168, "hand_frame": 0.0213},
}
PAPER_TABLE_II = {"single_cm": 1.719, "clutter_failures": 2}


RULE_KEYS = (
    "locate_by",
    "locate_top_fraction",
    "locate_edge_px",
    "anchor",
    "hand_anchor",
    "parent_unit",
)
"""The variant keys that change only where features are located, or what is done with
their votes (such variants share one run's traced paths: ``Tracer``'s ``also`` rules)."""


def variant(name: str) -> dict:
    """A ``VARIANTS`` entry, or several joined by '+' (their changes together, e.g.
    'crop323+edge')."""
    out: dict = {}
    for part in name.split("+"):
        if part not in VARIANTS:
            raise SystemExit(f"unknown variant {part!r}; choose from {', '.join(VARIANTS)}")
        out |= VARIANTS[part]
    return out


def describe(name: str) -> str:
    return "; ".join(DESCRIPTION[p] for p in name.split("+"))


def _feature_config(variant: dict) -> FeatureConfig:
    # Every idea is measured against the paper's method: anchoring and the consensus parent
    # only where asked.
    paper = {"anchor": False, "parent_unit": "max"}
    return FeatureConfig(**(paper | {k: variant[k] for k in RULE_KEYS if k in variant}))


def evaluator(dataset: str, variant: dict, also_rules: tuple = ()) -> Evaluator:
    """The ``Evaluator`` of ``dataset`` with one ``VARIANTS`` entry applied."""
    torch.set_num_threads(2)
    net = make_backbone(variant.get("backbone", "squeezenet1_1"), roles=variant.get("roles"))
    # The paper's input is always one size: the scene scale only where asked.
    crop = CropConfig(
        size=variant.get("crop_size", CropConfig.size), scene_scale=variant.get("scene_scale", 1.0)
    )
    return Evaluator(
        GraspDataset.open(dataset),
        net,
        _feature_config(variant),
        PerceptionConfig(crop=crop),
        also_rules=also_rules,
    )


def _commit() -> str:
    here = Path(__file__).resolve().parent
    out = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=here
    )
    return out.stdout.strip() or "unknown"


def _single_cm(avg: dict) -> float:
    """Table II's single-object figure: the mean over both types and the three effectors
    (cm)."""
    keys = ("hand_frame", "thumb_tip", "index_tip")
    return 100 * sum(avg[t][k] for t in ("cylinder", "cuboid") for k in keys) / 6


def dev(args) -> None:
    commit = _commit()
    # Variants that differ only in their location rule share one evaluator (and its traced
    # paths); any other variant gets its own.
    groups: dict = {}
    for name in args.variant:
        base = {k: v for k, v in variant(name).items() if k not in RULE_KEYS}
        groups.setdefault(json.dumps(base, sort_keys=True), []).append(name)
    for names in groups.values():
        rules = tuple(_feature_config(variant(n)).locate_rule() for n in names)
        ev = evaluator(args.dataset, variant(names[0]), also_rules=rules)
        for name in names:
            _dev_variant(args, ev, name, commit)


def _dev_variant(args, ev: Evaluator, name: str, commit: str) -> None:
    change = variant(name)
    ev.config = _feature_config(change)
    for tracer in ev.tracers.values():
        tracer.use_rule(ev.config.locate_rule())
    t0 = time.perf_counter()
    cv = ev.cross_validation("hier-feat")
    out = {
        "variant": name,
        "change": change,
        "dataset": args.dataset,
        "commit": commit,
        "average": cv["average"],
        "per_object": cv["per_object"],
        "single_cm": _single_cm(cv["average"]),
    }
    if args.clutter:
        cl = ev.clutter("hier-feat")
        out["clutter_failures"] = cl["failures"]
        out["clutter_total"] = cl["total"]
        # The object chosen by the model's conv-5 features first (grasp_in_scene's way).
        out["clutter_failures_chosen"] = ev.clutter("hier-feat", choose=True)["failures"]
    out["seconds"] = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{Path(args.dataset).stem}__{name}.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(name, json.dumps({k: out[k] for k in ("average", "single_cm")}, indent=1))
    print(f"wrote {path}", flush=True)


def _row(name: str, r: dict) -> str:
    a = r["average"]
    cells = [
        f"{100 * a[t][k]:.2f}"
        for t in ("cylinder", "cuboid")
        for k in ("thumb_tip", "index_tip", "hand_frame")
    ]
    clutter = f"{r['clutter_failures']}/{r['clutter_total']}" if "clutter_failures" in r else "-"
    if "clutter_failures_chosen" in r:
        clutter += f" ({r['clutter_failures_chosen']} chosen)"
    return f"| {name} | " + " | ".join(cells) + f" | {r['single_cm']:.3f} | {clutter} |"


def _reported(d: dict) -> dict:
    """The table's figures from a results file of cross_validation.py (Table I) or
    comparison.py (Table II: its hier-feat cross-validation and clutter)."""
    if "details" in d:
        hf = d["details"]["hier-feat"]
        out = {"average": hf["cross_validation"]["average"]}
        out |= {"clutter_failures": hf["clutter"]["failures"]}
        out |= {"clutter_total": hf["clutter"]["total"]}
        if "clutter_failures_chosen" in d:
            out["clutter_failures_chosen"] = d["clutter_failures_chosen"]["hier-feat"]
        out["table_ii"] = d["single_object_cv_error_cm"]
        out["table_ii_clutter"] = d["clutter_failures"]
    else:
        out = {"average": d["average"]}
    out["single_cm"] = _single_cm(out["average"])
    return out | {k: d[k] for k in ("commit", "command") if k in d}


def table(args) -> None:
    head = (
        "| variant | cyl thumb | cyl index | cyl hand | cub thumb | cub index | cub hand | "
        "Table II single (cm) | clutter failures |\n" + "|---|" + "---|" * 8
    )
    paper = {"average": PAPER_TABLE_I, "single_cm": PAPER_TABLE_II["single_cm"]}
    paper |= {"clutter_failures": 2, "clutter_total": 24}
    sections, result = [], {"commit": _commit(), "reported_seed": 2017, "dev": {}, "reported": {}}
    for stem in sorted({p.name.split("__")[0] for p in args.dev.glob("*__*.json")}):
        rows = []
        found = {f.name.split("__")[1][:-5]: f for f in args.dev.glob(f"{stem}__*.json")}
        order = [n for n in VARIANTS if n in found] + sorted(set(found) - set(VARIANTS))
        for name in order:
            r = json.loads(found[name].read_text())
            result["dev"].setdefault(stem, {})[name] = r
            rows.append(_row(f"{name}: {describe(name)}", r))
        seed = stem.rsplit("_s", 1)[-1]
        build = f"hiergrasp dataset build {'--paper ' if 'paper' in stem else ''}--seed {seed}"
        result["dev_seeds"] = result.get("dev_seeds", {}) | {stem: int(seed)}
        sections.append(
            f"### Development renders `{stem}` (`{build}`)\n\n{head}\n" + "\n".join(rows)
        )
    for item in args.reported or []:
        label, _, path = item.partition("=")
        r = _reported(json.loads(Path(path).read_text()))
        result["reported"][label] = r | {"file": path}
        text = f"### Reported: {label}\n\n{head}\n" + _row(label, r)
        if "table_ii" in r:
            text += "\n\nTable II on this set, all five methods (single-object cm; clutter "
            text += "failures of 24): " + ", ".join(
                f"{m} {v:.3f} / {r['table_ii_clutter'][m]}" for m, v in r["table_ii"].items()
            )
        sections.append(text)
    md = (
        "Cuboid precision ablation (issue 13, item 2): leave-one-object-out error (cm) of "
        "each idea, screened on development renders (other seeds than the reported "
        "datasets). Table II single: the mean of the six Table I figures; clutter: "
        "hier-feat failures of 24 with the whole scene in one mask (the paper's protocol), "
        "in parentheses where measured with the object chosen by the conv-5 features first "
        f"(`grasp_in_scene`'s way). Commit {result['commit']}; the reported sets are seed "
        "2017's.\n\n"
        f"{head}\n{_row('the paper (Ku et al. 2017)', paper)}\n\n"
        + "\n\n".join(sections)
        + "\n\n"
        + NOT_MEASURED
    )
    args.out.mkdir(parents=True, exist_ok=True)
    cmd = "python experiments/cuboid_ablation.py " + shlex.join(args.argv)
    result["command"] = cmd
    (args.out / "cuboid_ablation.json").write_text(json.dumps(result, indent=1) + "\n")
    (args.out / "cuboid_ablation.md").write_text(f"<!-- reproduce: {cmd} -->\n\n{md}\n")
    print(md)


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Runs a development variant (``dev``) or writes the table (``table``) with
    command-line arguments ``argv`` (default: the process's)."""
    argv = argv_or_sys(argv)
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("dev", help="one variant's cross-validation on a development dataset")
    d.add_argument("--dataset", required=True, help="a development dataset (not seed 2017)")
    d.add_argument("--variant", nargs="+", required=True, help=f"of {', '.join(VARIANTS)}")
    d.add_argument("--clutter", action="store_true", help="also the clutter failures")
    d.add_argument("--out", type=Path, default=Path("dev_results"))
    t = sub.add_parser("table", help="the ablation table from dev (and reported) results")
    t.add_argument("--dev", type=Path, default=Path("dev_results"))
    t.add_argument(
        "--reported",
        nargs="*",
        help="LABEL=FILE: a cross_validation.py or comparison.py results file on a reported set",
    )
    t.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    args.argv = argv
    {"dev": dev, "table": table}[args.command](args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
