"""Where a grasp trial's simulation time goes inside Drake: a native sampling profile of one
trial, split into the plant step's parts (contact geometry, hydroelastic surfaces, SAP),
our Python and the meshcat recording. Prints a Markdown table.

Reproduce:  .venv/bin/python benchmarks/profile_trial.py --model <cylinder.npz>
            [--object tumbler] [--xy 0.58 0.22] [--rate 100]
(needs a model, e.g. '.venv/bin/hiergrasp train --type cylinder --out <cylinder.npz>', and
py-spy, which is not one of the project's dependencies: '.venv/bin/pip install py-spy')

It runs ``hiergrasp trial`` under ``py-spy record --native`` (C++ frames of Drake included),
keeps the samples whose stack holds ``Simulator::AdvanceTo`` (perception and the diagram's
building are left out), and counts, for each part, the share of those samples whose stack
holds the part's frame (parts nest: the plant step holds the contact problem, which holds
the hydroelastic surfaces). Sampling slows the trial several times over, so its realtime
factor means nothing here; the shares are what the profile is for.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

PARTS = [
    ("plant step (C++)", "MultibodyPlant<double>::CalcStepUnrestricted"),
    ("  contact problem set-up", "SapDriver<double>::CalcContactProblemCache"),
    ("    contact pairs", "DiscreteUpdateManager<double>::CalcDiscreteContactPairs"),
    ("      geometry queries", "MultibodyPlant<double>::CalcGeometryContactData"),
    (
        "        hydroelastic surfaces",
        "ProximityEngine<double>::Impl::ComputeContactSurfacesWithFallback",
    ),
    ("          compliant-compliant", "hydroelastic::CalcCompliantCompliant<double>"),
    ("          rigid-compliant", "hydroelastic::CalcRigidCompliant<double>"),
    ("        geometry pose updates", "SceneGraph<double>::CalcPoseUpdate"),
    ("  SAP solve", "SapSolver<double>::SolveWithGuess"),
    ("our Python (any .py frame)", ".py:"),
    ("  the sequencer", "sequencer.py"),
    ("  the kinematics", "kinematics.py"),
    ("  the gravity feed-forward", "gravity.py"),
    ("publishing (meshcat recording)", "Simulator<double>::HandlePublish"),
]
"""(row, a substring of a stack frame that marks it)."""


def shares(raw: Path) -> tuple[int, dict[str, float]]:
    """(samples in ``AdvanceTo``, {part: share of them}) from py-spy's raw output (one
    ``frame;frame;... count`` line per distinct stack)."""
    total, hits = 0, dict.fromkeys((name for name, _ in PARTS), 0)
    for line in raw.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames = stack.split(";")
        at = next((i for i, f in enumerate(frames) if "Simulator<double>::AdvanceTo" in f), None)
        if at is None:
            continue
        n = int(count)
        total += n
        below = frames[at:]
        for name, mark in PARTS:
            if any(mark in f for f in below):
                hits[name] += n
    return total, {k: v / total for k, v in hits.items()} if total else {}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", required=True, help="a model of the object's grasp type")
    p.add_argument("--object", default="tumbler")
    p.add_argument("--xy", type=float, nargs=2, default=[0.58, 0.22])
    p.add_argument("--rate", type=int, default=100, help="samples per second")
    args = p.parse_args()
    spy = shutil.which("py-spy") or shutil.which("py-spy", path=str(Path(sys.executable).parent))
    if spy is None:
        sys.exit("py-spy is not installed: '.venv/bin/pip install py-spy' (a profiling tool)")
    hiergrasp = Path(sys.executable).parent / "hiergrasp"
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "profile.txt"
        cmd = [spy, "record", "--native", "-r", str(args.rate), "-f", "raw", "-o", str(raw)]
        cmd += ["--", str(hiergrasp), "trial", "--model", args.model, "--object", args.object]
        cmd += ["--xy", *map(str, args.xy), "--out", str(Path(tmp) / "trial")]
        subprocess.run(cmd, check=True)
        total, part = shares(raw)
    print(f"{args.object} at {args.xy}: {total} samples in Simulator.AdvanceTo\n")
    print("| part | share of AdvanceTo |\n|---|---|")
    for name, _ in PARTS:
        print(f"| {name.replace('  ', '&nbsp;&nbsp;')} | {100 * part.get(name, 0):.1f} % |")


if __name__ == "__main__":
    main()
