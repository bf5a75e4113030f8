"""Dataset builder memory: peak resident memory (RSS) against the number of records written.

Reproduce:  .venv/bin/python benchmarks/bench_dataset.py [--store 200 2000]
            [--generate 20 100] [--base ../wt-base]

Two measurements, each in a fresh process (peak RSS is the child's ``ru_maxrss``):

- ``--store N``: the writer alone (``DatasetWriter``, the sealed HDF5 file) appending N
  records: the first 20 of ``--source`` (real renders) again and again under new ids; no
  rendering. Whether the file is written as the records come, with memory that does not
  grow with their number.
- ``--generate N``: the whole builder (``dataset.generate.generate``: render, demonstrate,
  check, write) for the first N records of the default dataset plan, with the RSS after
  every record, so the growth per record is visible (a full build of 2,000 records takes
  hours on a 2-core machine; the growth measured here is what such a build would add).

With ``--base``, each measurement also runs on that checkout and the table shows both.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def store(n: int, folder: Path, source: str) -> dict:
    """Writes n records with ``DatasetWriter``: the first 20 records of ``source`` (real
    renders, so they compress as real ones do), again and again under new ids."""
    import dataclasses

    from drake_hiergrasp.dataset.store import DatasetWriter, GraspDataset

    with GraspDataset.open(source) as ds:
        pool = [ds[i] for i in range(min(20, len(ds)))]
    first = pool[0]
    start = _rss_mb()
    t0 = time.perf_counter()
    writer = DatasetWriter(
        folder / "store.h5", {}, list(first.joint_names), list(first.X_CF), first.frame.depth.shape
    )
    for i in range(n):
        r = pool[i % len(pool)]
        writer.append(dataclasses.replace(r, record_id=f"{r.split}/{r.object_name}/{i:05d}"))
    path = writer.close()
    seconds = time.perf_counter() - t0
    GraspDataset.open(path).close()  # the sealed file reads back
    size = path.stat().st_size / 2**20
    return {"records": n, "start_mb": start, "peak_mb": _peak_mb(), "file_mb": size, "s": seconds}


def generate_rss(n: int, folder: Path) -> dict:
    """The builder for the first n records of the default plan, RSS after each record."""
    import drake_hiergrasp.dataset.generate as gen

    config = gen.DatasetConfig()
    jobs = gen.plan_jobs(config)[:n]
    trace = []
    real_plan = gen.plan_jobs
    gen.plan_jobs = lambda _config: jobs  # the first n records of the default plan
    real_make = gen.DatasetGenerator.make_record

    def make_record(self, job):
        record = real_make(self, job)
        trace.append(_rss_mb())
        return record

    gen.DatasetGenerator.make_record = make_record
    t0 = time.perf_counter()
    try:
        gen.generate(config, folder / "generated.h5", progress=False)
    finally:
        gen.plan_jobs, gen.DatasetGenerator.make_record = real_plan, real_make
    return {
        "records": n,
        "peak_mb": _peak_mb(),
        "rss_trace_mb": trace,
        "s": time.perf_counter() - t0,
    }


def _child(kind: str, n: int, checkout: Path, source: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", kind, str(n), str(out)]
        cmd += ["--source", source]
        env = dict(os.environ, PYTHONPATH=str(checkout))
        subprocess.run(cmd, check=True, env=env, cwd=Path.cwd())
        return json.loads(out.read_text())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--store", type=int, nargs="*", default=[200, 2000])
    p.add_argument("--generate", type=int, nargs="*", default=[])
    p.add_argument("--base", type=Path)
    p.add_argument("--source", default="data/r2_grasps.h5", help="records for --store")
    p.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        kind, n, out = args.child
        with tempfile.TemporaryDirectory() as tmp:
            if kind == "store":
                res = store(int(n), Path(tmp), args.source)
            else:
                res = generate_rss(int(n), Path(tmp))
            Path(out).write_text(json.dumps(res))
        return
    here = Path(__file__).resolve().parents[1]
    sides = {"base": args.base, "this": here} if args.base else {"this": here}
    print(
        "| measurement | records | "
        + " | ".join(f"{s}: peak RSS (MB)" for s in sides)
        + " | notes |"
    )
    print("|---|---|" + "---|" * len(sides) + "---|")
    for n in args.store:
        res = {s: _child("store", n, c, args.source) for s, c in sides.items()}
        r = res["this"]
        print(
            f"| writer alone, real 640x480 records again and again | {n} | "
            + " | ".join(f"{res[s]['peak_mb']:.0f}" for s in sides)
            + f" | file {r['file_mb']:.0f} MB, {r['s']:.0f} s; RSS before writing "
            f"{r['start_mb']:.0f} MB |"
        )
    for n in args.generate:
        res = {s: _child("generate", n, c, args.source) for s, c in sides.items()}
        cells = []
        for s in sides:
            tr = res[s]["rss_trace_mb"]
            k = len(tr) // 2
            per = (tr[-1] - tr[k]) / max(1, len(tr) - 1 - k)
            cells.append(
                f"{s}: RSS {tr[0]:.0f} MB after record 1, {tr[k]:.0f} after {k + 1}, "
                f"{tr[-1]:.0f} after {len(tr)} ({per:+.1f} MB/record over the second "
                f"half), {res[s]['s']:.0f} s"
            )
        print(
            f"| whole builder (render, IK, write) | {n} | "
            + " | ".join(f"{res[s]['peak_mb']:.0f}" for s in sides)
            + " | "
            + "; ".join(cells)
            + " |"
        )


if __name__ == "__main__":
    main()
