"""The fuzz campaign of issue 16: mutated files fed to every loader, one process per case.

    nice .venv/bin/python benchmarks/fuzz_campaign.py --cases 300

For each loader (``tests/fuzzing.py``: dataset HDF5, model .npz, depth, colour, intrinsics,
camera pose, scenario YAML, object-set YAML, weights) and each mode (``bytes``,
``structure``) it runs ``--cases`` cases, each from its own seed (``random.Random(seed)``,
seeds ``0 .. cases - 1`` offset per loader and mode), each in a forked child process (the
parent has imported everything once, so a case costs milliseconds) with a timeout: a child
that does not answer in time is killed and counted as a hang, one that dies without
answering as a crash. It writes a Markdown table of the outcomes to
``experiments/results/fuzz_campaign.md`` (with this command at its top) and the examples
of anything but ``accepted-valid`` / ``rejected`` to ``fuzz_campaign.json`` beside it.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import random
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import fuzzing  # noqa: E402

OUTCOMES = ("accepted-valid", "rejected", "unexpected", "hang", "crash", "accepted-invalid")


def _child(conn, key: str, files, work: str, mode: str, seed: int) -> None:
    try:
        loader = fuzzing.LOADERS[key]()
        out = fuzzing.run_case(loader, files, Path(work), mode, random.Random(seed))
    except BaseException as e:  # a failure of the harness itself, reported as such
        out = ("unexpected", f"harness: {type(e).__name__}: {e}")
    conn.send(out)
    conn.close()


def run(key: str, mode: str, cases: int, base: Path, seed0: int, timeout: float) -> dict:
    loader = fuzzing.LOADERS[key]()
    seed_dir = base / f"{key}-{mode}-seed"
    seed_dir.mkdir(parents=True)
    files = loader.seed(seed_dir)
    ctx = mp.get_context("fork")
    counts: Counter = Counter()
    guarded = 0  # rejected by a loader's own timeout guard (GraspDataset.open)
    examples: dict[str, list] = {}
    t0 = time.perf_counter()
    for i in range(cases):
        seed = seed0 + i
        work = base / f"{key}-{mode}-{i}"
        work.mkdir()
        parent, child = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_child, args=(child, key, files, str(work), mode, seed))
        p.start()
        child.close()
        if parent.poll(timeout):
            try:
                outcome, detail = parent.recv()
            except EOFError:
                outcome, detail = "crash", f"exit code {p.exitcode}"
        else:
            p.kill()
            outcome, detail = "hang", f"no answer in {timeout:g} s"
        p.join(5)
        if outcome == "rejected" and p.exitcode not in (0, None):
            outcome, detail = "crash", f"exit code {p.exitcode} after answering"
        parent.close()
        counts[outcome] += 1
        if outcome == "rejected" and "did not finish" in detail:
            guarded += 1
        if outcome not in ("accepted-valid", "rejected"):
            examples.setdefault(outcome, []).append({"seed": seed, "detail": detail})
        for f in work.iterdir():
            f.unlink()
        work.rmdir()
    return {
        "loader": loader.name,
        "mode": mode,
        "cases": cases,
        "counts": {o: counts.get(o, 0) for o in OUTCOMES},
        "seconds": time.perf_counter() - t0,
        "guard_timeouts": guarded,
        "examples": {k: v[:10] for k, v in examples.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=300, help="cases per loader and mode")
    ap.add_argument("--loaders", default=",".join(fuzzing.LOADERS), help="comma-separated")
    ap.add_argument("--resealed-cases", type=int, default=100,
                    help="cases of byte damage before sealing (h5py's own robustness)")  # fmt: skip
    ap.add_argument("--timeout", type=float, default=None, help="seconds per case")
    ap.add_argument("--out", type=Path, default=ROOT / "experiments" / "results")
    args = ap.parse_args()
    os.environ.setdefault("DRAKE_HIERGRASP_CACHE", tempfile.mkdtemp(prefix="fuzz-cache-"))
    import torch

    torch.set_num_threads(1)
    rows = []
    with tempfile.TemporaryDirectory(prefix="fuzz-") as tmp:
        base = Path(tmp)
        plan = [(k, m, args.cases) for k in args.loaders.split(",") for m in ("bytes", "structure")]
        if "dataset" in args.loaders.split(",") and args.resealed_cases:
            fuzzing.LOADERS["dataset_resealed"] = fuzzing.DatasetResealedBytes
            plan.append(("dataset_resealed", "bytes", args.resealed_cases))
        for n, (key, mode, cases) in enumerate(plan):
            timeout = args.timeout or fuzzing.LOADERS[key].max_seconds
            row = run(key, mode, cases, base, 100_000 * n, timeout)
            rows.append(row)
            print(f"{row['loader']:45s} {mode:9s} {row['counts']} {row['seconds']:.0f} s",
                  flush=True)  # fmt: skip
    cmd = "nice .venv/bin/python benchmarks/fuzz_campaign.py " + " ".join(sys.argv[1:])
    lines = [
        "# Fuzz campaign: mutated input files fed to every loader",
        "",
        f"Command: `{cmd.strip()}` (written by `benchmarks/fuzz_campaign.py`; cases and "
        "loaders in `tests/fuzzing.py`).",
        "",
        "One forked process per case, with a timeout (a hang is a case that did not answer in "
        "time, a crash one whose process died). *rejected*: the loader raised the project's "
        "error (`HiergraspError`: one line naming the file and field, exit 2 in the CLI); "
        "*unexpected*: any other exception; *accepted-invalid*: loaded, but an independent "
        "oracle finds invalid geometry or values (non-rigid pose, bad intrinsics, NaN, indices "
        "out of range, values Drake rejects).",
        "",
        "| loader | mode | cases | accepted-valid | rejected | unexpected | hang | crash "
        "| accepted-invalid | seconds |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        c = r["counts"]
        lines.append(
            f"| {r['loader']} | {r['mode']} | {r['cases']} | "
            + " | ".join(str(c[o]) for o in OUTCOMES)
            + f" | {r['seconds']:.0f} |"
        )
    total = Counter()
    for r in rows:
        total.update(r["counts"])
    lines += [
        f"| **all** | | **{sum(r['cases'] for r in rows)}** | "
        + " | ".join(f"**{total[o]}**" for o in OUTCOMES)
        + f" | {sum(r['seconds'] for r in rows):.0f} |",
        "",
    ]
    for r in rows:
        if r["guard_timeouts"]:
            lines.append(
                f"{r['loader']} ({r['mode']}): {r['guard_timeouts']} of the rejected cases "
                "are files on which h5py spun; `GraspDataset.open`'s guard (the metadata read "
                "in a child process, killed after 30 s) refused them."
            )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fuzz_campaign.md").write_text("\n".join(lines))
    (args.out / "fuzz_campaign.json").write_text(json.dumps(rows, indent=1) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
