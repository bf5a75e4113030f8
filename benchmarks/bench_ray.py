"""Fan-out speed: grasp trials per minute with 1 and 2 local worker processes, a local Ray
runtime (2 CPUs) and a 2-node Ray cluster on this machine (1 CPU each), plus each mode's
start-up and overhead per task, and what a trial costs in traffic and worker start-up.

Reproduce:  .venv/bin/python benchmarks/bench_ray.py --dataset data/r2_grasps_paper.h5 \\
                --models-dir data/models_paper
(the models: 'experiments/grasp_trials.py --dataset data/r2_grasps_paper.h5 --models-dir
data/models_paper' learns them once; the Ray modes need root: they run in a private network
namespace, 'unshare -n', where loopback is the only interface, so Ray stays on 127.0.0.1)

The same trials (the first novel scenes of the dataset, hier-feat) run in every mode; the
overhead per task comes from jobs that do nothing (``drake_hiergrasp.jobs.probe``):
(time of N jobs - time of 1 job) / (N - 1); start-up is the time of the first such job
(spawning the processes; for Ray starting the runtime or the cluster). Ray keeps its
worker processes from run to run, the local pool starts new ones for every run. Writes
experiments/results/bench_ray.{md,json}.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve()
MODES = ("pool1", "pool2", "ray-local", "ray-cluster")


def _runner(mode: str):
    from drake_hiergrasp.jobs import Runner

    if mode.startswith("pool"):
        return Runner(workers=int(mode[4:]), progress=False)
    return Runner(workers=2, ray=True, progress=False)


def _trial_jobs(args) -> list[dict]:
    from drake_hiergrasp.experiments.grasp_trials import jobs_from_dataset

    jobs = jobs_from_dataset(args.dataset, 1, Path("."), methods=("hier-feat",))[: args.trials]
    for j in jobs:
        j.pop("html", None)
        j["max_time"] = args.max_time
    return jobs


def measure(mode: str, args) -> dict:
    """One mode's figures (run here; Ray modes inside the namespace, see ``main``)."""
    from drake_hiergrasp.experiments.grasp_trials import run_trials
    from drake_hiergrasp.jobs import Job, probe, run_jobs

    runner = _runner(mode)
    out: dict = {"mode": mode}
    t0 = time.perf_counter()  # start-up: the cluster's too
    if mode == "ray-cluster":
        import ray
        from ray.cluster_utils import Cluster

        cluster = Cluster(
            initialize_head=True,
            head_node_args={"num_cpus": 1, "include_dashboard": False},
        )
        cluster.add_node(num_cpus=1)
        ray.init(address=cluster.address, log_to_driver=False)
    run_jobs([Job("0", {})], probe, runner)
    out["startup_s"] = time.perf_counter() - t0
    n = args.overhead_jobs
    t0 = time.perf_counter()
    run_jobs([Job(str(i), {}) for i in range(n)], probe, runner)
    t_n = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_jobs([Job("0", {})], probe, runner)
    t_1 = time.perf_counter() - t0
    out["overhead_ms_per_task"] = 1000 * (t_n - t_1) / (n - 1)

    jobs = _trial_jobs(args)
    model_files = {
        t: (Path(args.models_dir) / f"{t}.npz").read_bytes() for t in ("cylinder", "cuboid")
    }
    t0 = time.perf_counter()
    results = run_trials(jobs, runner, model_files, "squeezenet1_1", {})
    wall = time.perf_counter() - t0
    out |= {
        "trials": len(results),
        "trials_s": wall,
        "trials_per_min": 60 * len(results) / wall,
        "successes": sum(r["result"]["success"] for r in results),
        "hosts_pids": len({(r["worker"]["host"], r["worker"]["pid"]) for r in results}),
        "result_bytes_per_trial": sum(len(json.dumps(r["result"])) for r in results) / len(results),
        "shared_bytes": sum(len(b) for b in model_files.values()),
        "outcomes": [r["result"]["success"] for r in results],
    }
    if mode == "ray-cluster":
        ray.shutdown()
        cluster.shutdown()
    return out


def worker_startup_s(args) -> float:
    """Seconds a fresh process takes to import the pipeline and build a trial worker's
    state (backbone + models): what every new worker pays once."""
    code = (
        "import time; t0 = time.perf_counter();"
        "from pathlib import Path;"
        "from drake_hiergrasp.experiments.grasp_trials import trial_worker;"
        f"m = {{t: (Path({str(args.models_dir)!r}) / f'{{t}}.npz').read_bytes()"
        " for t in ('cylinder', 'cuboid')};"
        "trial_worker(m, 'squeezenet1_1'); print(time.perf_counter() - t0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(r.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", default="data/r2_grasps_paper.h5")
    p.add_argument("--models-dir", default="data/models_paper")
    p.add_argument("--trials", type=int, default=6)
    p.add_argument("--max-time", type=float, default=20.0, help="simulated s per trial")
    p.add_argument("--overhead-jobs", type=int, default=200)
    p.add_argument("--modes", nargs="*", default=list(MODES), choices=MODES)
    p.add_argument("--out", type=Path, default=Path("experiments/results"))
    p.add_argument("--inner", default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.inner:  # a Ray mode, inside the network namespace
        print("RESULT " + json.dumps(measure(args.inner, args)), flush=True)
        return
    rows, load = [], [os.getloadavg()[0]]
    for mode in args.modes:
        print(f"{mode} ...", flush=True)
        if mode.startswith("pool"):
            rows.append(measure(mode, args))
            continue
        inner = [sys.executable, str(HERE), *sys.argv[1:], "--inner", mode]
        env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
        r = subprocess.run(
            ["unshare", "-n", "bash", "-c", 'ip link set lo up && exec "$@"', "bash", *inner],
            capture_output=True,
            text=True,
            env=env,
        )
        found = [x for x in r.stdout.splitlines() if x.startswith("RESULT ")]
        if r.returncode != 0 or not found:
            raise SystemExit(f"{mode} failed:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}")
        rows.append(json.loads(found[-1][7:]))
    startup = worker_startup_s(args)
    load.append(os.getloadavg()[0])
    lines = [
        f"{rows[0]['trials']} hier-feat grasp trials (up to {args.max_time:g} simulated s) "
        f"of {args.dataset}, this machine ({os.cpu_count()} cores, shared with other work: "
        f"load average {load[0]:.1f} at the start, {load[1]:.1f} at the end).",
        "",
        "| mode | trials/min | trials (s) | start-up (s) | overhead per task (ms) | workers used |",
        "|---|---|---|---|---|---|",
    ]
    names = {
        "pool1": "1 local process",
        "pool2": "2 local processes",
        "ray-local": "Ray, local runtime (2 CPUs)",
        "ray-cluster": "Ray, 2-node local cluster (1 CPU each)",
    }
    for r in rows:
        lines.append(
            f"| {names[r['mode']]} | {r['trials_per_min']:.2f} | {r['trials_s']:.0f} | "
            f"{r['startup_s']:.1f} | {r['overhead_ms_per_task']:.1f} | {r['hosts_pids']} |"
        )
    same = all(r["outcomes"] == rows[0]["outcomes"] for r in rows)
    lines += [
        "",
        f"Same trial outcomes in every mode: {'yes' if same else 'NO'}. Per trial: "
        f"{rows[0]['result_bytes_per_trial'] / 1000:.1f} kB of result; shared once per "
        f"run: {rows[0]['shared_bytes'] / 1000:.0f} kB of models; a new worker's start-up "
        f"(imports, backbone, models): {startup:.1f} s.",
    ]
    md = "\n".join(lines)
    cmd = "python benchmarks/bench_ray.py " + " ".join(sys.argv[1:])
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_ray.json").write_text(
        json.dumps(
            {"command": cmd, "rows": rows, "worker_startup_s": startup, "load_average": load},
            indent=1,
        )
        + "\n"
    )
    (args.out / "bench_ray.md").write_text(f"<!-- reproduce: {cmd} -->\n\n{md}\n")
    print(md)


if __name__ == "__main__":
    main()
