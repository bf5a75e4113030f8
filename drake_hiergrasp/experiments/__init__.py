"""The paper's experiments (Tables I-III) and this project's own, as modules.

Each module has ``main(argv: list[str] | None = None) -> int``, called by
``hiergrasp evaluate <name> [options]`` and by the thin scripts ``experiments/<module>.py``
of a source checkout. They write Markdown + JSON to ``experiments/results/`` of the current
working directory (or ``--out``).
"""

from __future__ import annotations

import importlib

EXPERIMENTS = {
    "cv": "cross_validation",
    "compare": "comparison",
    "trials": "grasp_trials",
    "cuboid-errors": "cuboid_errors",
    "layer-mapping": "layer_mapping",
    "real-frames": "real_frames",
    "real-frames-ablation": "real_frames_ablation",
    "real-frames-draws": "real_frames_draws",
    "cuboid-ablation": "cuboid_ablation",
}
"""``hiergrasp evaluate`` names → modules of this package: Table I (cv), Table II
(compare), Table III (trials), and the project's own analyses."""


def module_name(name: str) -> str | None:
    """The module of an experiment given by its short name or its module name (None when
    there is no such experiment)."""
    if name in EXPERIMENTS:
        return EXPERIMENTS[name]
    return name if name in EXPERIMENTS.values() else None


def run(name: str, argv: list[str]) -> int:
    """Runs experiment ``name`` with command-line arguments ``argv``; its exit status."""
    module = module_name(name)
    if module is None:
        raise KeyError(name)
    mod = importlib.import_module(f"{__name__}.{module}")
    return int(mod.main(argv, prog=f"hiergrasp evaluate {name}") or 0)
