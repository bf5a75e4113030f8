"""Fan-out of independent jobs (grasp trials, cross-validation folds, frames, records):
in this process, in a pool of local worker processes, or as Ray tasks on a cluster.

A job has a stable id and a JSON-able payload; ``work(state, payload) -> dict`` turns it
into a JSON-able result. ``state`` is built once per worker process by ``setup(*shared)``
(the backbone, the models, an open dataset) and kept for every later job that worker
runs; ``shared`` goes to each worker once (Ray: through the object store, ``ray.put``
once per run). ``work`` and ``setup`` must be module-level functions (they are sent to
other processes by reference).

Every job appears exactly once in the outcome: its result, or a failure with the reason.
A job whose worker process dies (killed, or a simulation that aborts inside Drake) is run
again, at most ``max_retries`` times, then recorded as failed; an exception raised by
``work`` is recorded at once (it would raise again). With a results file, each outcome is
appended as one JSON line as it arrives, and ``resume`` skips the jobs it holds a result
of (failed ones run again), so an interrupted run continues where it stopped.

No Drake or torch here; Ray is imported only when asked for.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing as mp
import os
import socket
import time
import traceback
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drake_hiergrasp.errors import UsageError

WORKER_DIED = "worker process died"
"""Start of the reason recorded for a job whose worker died on every attempt."""


@dataclass(frozen=True)
class Job:
    """One unit of work: a stable ``id`` (unique in its run; the key ``resume`` matches)
    and a JSON-able ``payload`` for ``work``."""

    id: str
    payload: dict


@dataclass(frozen=True)
class Runner:
    """Where and how jobs run.

    ``workers`` 0 runs them one after another in this process (no isolation: a crash ends
    the run); ``workers`` N >= 1 in N local worker processes (spawned, one job at a time
    each). ``ray`` runs them as Ray tasks instead: a local Ray runtime with ``workers``
    CPUs (all of them when 0), or the cluster at ``ray_address`` (``auto`` or
    ``HOST:PORT``)."""

    workers: int = 1
    ray: bool = False
    ray_address: str | None = None
    max_retries: int = 2
    """Runs of a job after its worker died, before it is recorded as failed."""
    results: Path | None = None
    """JSON Lines file each outcome is appended to as it arrives (None: none)."""
    resume: bool = False
    """Skip the jobs ``results`` holds a result of (the file must come from the same
    settings); the jobs it records as failed run again."""
    progress: bool = True
    """A tqdm progress bar over finished jobs."""
    cpus_per_job: float = 1.0
    """Ray: CPUs a job reserves."""

    @property
    def where(self) -> str:
        """A short description for logs and results files."""
        if self.ray:
            return f"ray ({self.ray_address or 'local'})"
        return "inline" if self.workers == 0 else f"{self.workers} local processes"


def add_runner_options(p: argparse.ArgumentParser, workers: int = 1) -> None:
    """The command-line options of ``runner_from_args``: ``--workers``, ``--ray``,
    ``--ray-address``, ``--max-retries`` and ``--resume``."""
    g = p.add_argument_group("where the jobs run")
    g.add_argument(
        "--workers",
        type=int,
        default=workers,
        help=f"local worker processes (0: in this process; default {workers}); with --ray "
        "the local Ray runtime's CPUs (0: all)",
    )
    g.add_argument("--ray", action="store_true", help="run the jobs as tasks of a local Ray")
    g.add_argument(
        "--ray-address",
        default=None,
        metavar="auto|HOST:PORT",
        help="run the jobs on this Ray cluster (implies --ray)",
    )
    g.add_argument(
        "--max-retries",
        type=int,
        default=2,
        help="runs of a job after its worker process died, before it is recorded as failed",
    )
    g.add_argument(
        "--resume",
        action="store_true",
        help="skip the jobs with a result in the results' .jsonl file (same settings); "
        "failed ones run again",
    )


def runner_from_args(args: argparse.Namespace, results: Path | None) -> Runner:
    """The ``Runner`` the options of ``add_runner_options`` ask for, appending to
    ``results``."""
    if args.workers < 0:
        raise UsageError(f"--workers {args.workers}: give 0 (in this process) or more")
    if args.max_retries < 0:
        raise UsageError(f"--max-retries {args.max_retries}: give 0 or more")
    return Runner(
        workers=args.workers,
        ray=bool(args.ray or args.ray_address),
        ray_address=args.ray_address,
        max_retries=args.max_retries,
        results=results,
        resume=args.resume,
    )


@dataclass
class Outcome:
    """What became of one job: ``result`` (``ok``) or ``error``; ``attempts`` runs;
    ``host`` and ``pid`` of the worker that finished it; ``seconds`` of that run."""

    id: str
    ok: bool
    result: dict | None = None
    error: str = ""
    attempts: int | None = 1
    """Runs it took (None on Ray, which retries a task without saying how often)."""
    host: str = ""
    pid: int = 0
    node: str = ""
    seconds: float = 0.0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


# ---------------------------------------------------------------------------- worker side

_STATE: dict[str, Any] = {}
"""Per worker process: the state ``setup`` built, by setup key."""


def _state(setup: Callable | None, key: str, shared: Callable[[], tuple]) -> Any:
    if setup is None:
        return None
    if key not in _STATE:
        _STATE.clear()  # a new run: drop an earlier run's models (Ray keeps workers)
        _STATE[key] = setup(*shared())
    return _STATE[key]


def _call(work: Callable, state: Any, job_id: str, payload: dict) -> dict:
    """Runs one job in a worker: the ``Outcome`` fields of a finished run (a ``work``
    exception is an outcome too; only the process's death is not)."""
    t0 = time.perf_counter()
    base = {"id": job_id, "host": socket.gethostname(), "pid": os.getpid()}
    try:
        result = work(state, payload)
    except Exception as e:  # recorded, not retried: it would raise again
        tb = traceback.format_exc(limit=-3)
        return base | {"ok": False, "error": f"{type(e).__name__}: {e}\n{tb}".strip()}
    return base | {"ok": True, "result": result, "seconds": time.perf_counter() - t0}


_SETUP_ERRORS: dict[str, str] = {}
"""Per local worker process: why ``setup`` failed, by setup key."""


def _pool_init(setup: Callable | None, key: str, shared: tuple) -> None:
    try:
        _state(setup, key, lambda: shared)
    except Exception as e:  # reported with each job, rather than as a dead pool
        _SETUP_ERRORS[key] = f"setup failed: {type(e).__name__}: {e}"


def _pool_call(work: Callable, setup: Callable | None, key: str, job_id: str, payload: dict):
    if key in _SETUP_ERRORS:
        return {"id": job_id, "ok": False, "error": _SETUP_ERRORS[key], "pid": os.getpid()}
    return _call(work, _STATE.get(key) if setup is not None else None, job_id, payload)


def _ray_call(work, setup, key, shared_ref, job_id, payload):
    import ray

    # ``shared_ref`` arrives inside a list, so Ray leaves it a reference: it is fetched
    # only by a worker that has not built the state yet.
    state = _state(setup, key, lambda: ray.get(shared_ref[0]))
    out = _call(work, state, job_id, payload)
    out["node"] = ray.get_runtime_context().get_node_id()
    return out


def probe(state: Any, payload: dict) -> dict:
    """A job for tests and benchmarks: writes ``<payload["pid_dir"]>/<id>.pid`` (when
    given) so a test can find and kill its worker, sleeps ``payload["seconds"]``, and
    says where it ran and what ``setup`` gave."""
    if payload.get("pid_dir"):
        Path(payload["pid_dir"], f"{payload['id']}.pid").write_text(str(os.getpid()))
    time.sleep(float(payload.get("seconds", 0.0)))
    if payload.get("raise"):
        raise ValueError(payload["raise"])
    return {"value": payload.get("value"), "state": state, "pid": os.getpid()}


def probe_setup(*shared: Any) -> dict:
    """``setup`` for ``probe``: counts its calls in this process (once per worker)."""
    _PROBE_SETUPS.append(os.getpid())
    return {"shared": list(shared), "setups_in_this_process": len(_PROBE_SETUPS)}


_PROBE_SETUPS: list[int] = []


# ---------------------------------------------------------------------------- driver side


@dataclass
class _Log:
    """The results file: outcomes appended as JSON lines after a header line that holds
    the run's settings (``signature``)."""

    path: Path | None
    signature: dict
    done: dict[str, dict] = field(default_factory=dict)

    def open(self, resume: bool) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if resume and self.path.exists():
            lines = self.path.read_text().splitlines()
            header = json.loads(lines[0]) if lines else {}
            if header.get("signature") != self.signature:
                raise UsageError(
                    f"--resume: {self.path} was written with other settings "
                    f"({header.get('signature')}, now {self.signature}); run without "
                    "--resume to start again, or with the same options"
                )
            for line in lines[1:]:
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:  # the line an interrupted run left half written
                    continue
                if rec.get("ok"):  # failed jobs run again
                    self.done[rec["id"]] = rec
            # Rewrite with the finished jobs only (and no torn last line), so that every
            # job ends up in the file once.
            self.path.write_text(
                "\n".join([json.dumps(header), *map(json.dumps, self.done.values())]) + "\n"
            )
            return
        self.path.write_text(json.dumps({"signature": self.signature}) + "\n")

    def append(self, outcome: Outcome) -> None:
        if self.path is None:
            return
        with self.path.open("a") as f:
            f.write(_dumps(outcome.as_dict()) + "\n")
            f.flush()


def _dumps(value: Any) -> str:
    """JSON of a result; numpy scalars and arrays become numbers and lists."""

    def plain(o):
        if hasattr(o, "tolist"):
            return o.tolist()
        raise TypeError(f"a job's result holds a {type(o).__name__}, which is not JSON")

    return json.dumps(value, default=plain)


def run_jobs(
    jobs: Sequence[Job],
    work: Callable[[Any, dict], dict],
    runner: Runner | None = None,
    setup: Callable[..., Any] | None = None,
    shared: tuple = (),
    signature: dict | None = None,
    desc: str = "jobs",
    json_results: bool = True,
) -> dict[str, Outcome]:
    """Runs every job once (see the module docstring); the outcomes by job id, in the
    order of ``jobs``. ``signature`` (JSON-able) names the settings the results file's
    jobs were run with; ``resume`` refuses a file written with another one.
    ``json_results`` False: results are objects (dataset records), passed on as they are,
    with no results file."""
    from tqdm import tqdm

    runner = runner or Runner()
    if not json_results:
        runner = dataclasses.replace(runner, results=None, resume=False)
    ids = [j.id for j in jobs]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"job ids must be unique; repeated: {', '.join(dup[:5])}")
    log = _Log(runner.results, signature or {})
    log.open(runner.resume)
    outcomes = {i: Outcome(**log.done[i]) for i in ids if i in log.done}
    pending = [j for j in jobs if j.id not in outcomes]
    key = f"{getattr(setup, '__qualname__', '')}:{uuid.uuid4().hex}"  # this run's state
    bar = tqdm(total=len(jobs), initial=len(outcomes), desc=desc, disable=not runner.progress)

    def finished(o: Outcome) -> None:
        # Through JSON, as a resumed run reads it back: every mode gives the same types.
        if json_results and o.result is not None:
            o.result = json.loads(_dumps(o.result))
        outcomes[o.id] = o
        log.append(o)
        bar.update()

    try:
        if not pending:
            pass
        elif runner.ray:
            _run_ray(pending, work, setup, key, shared, runner, finished)
        elif runner.workers == 0:
            state = _state(setup, key, lambda: shared)
            for j in pending:
                finished(Outcome(**_call(work, state, j.id, j.payload)))
        else:
            _run_pool(pending, work, setup, key, shared, runner, finished)
    finally:
        bar.close()
    return {i: outcomes[i] for i in ids}


def _run_pool(jobs, work, setup, key, shared, runner: Runner, finished) -> None:
    """``runner.workers`` one-process pools, one job in each at a time, so a worker that
    dies names its job: that job is run again in a fresh process (up to
    ``max_retries``), the others go on."""
    ctx = mp.get_context("spawn")

    def pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            1, mp_context=ctx, initializer=_pool_init, initargs=(setup, key, shared)
        )

    queue = list(jobs)
    attempts = {j.id: 0 for j in jobs}
    slots = [pool() for _ in range(min(runner.workers, len(jobs)))]
    running: dict[Future, tuple[int, Job]] = {}
    try:
        while queue or running:
            for s, ex in enumerate(slots):
                if queue and not any(k == s for k, _ in running.values()):
                    job = queue.pop(0)
                    attempts[job.id] += 1
                    f = ex.submit(_pool_call, work, setup, key, job.id, job.payload)
                    running[f] = (s, job)
            done, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for f in done:
                s, job = running.pop(f)
                try:
                    out = f.result()
                except BrokenProcessPool:
                    slots[s].shutdown(wait=False, cancel_futures=True)
                    slots[s] = pool()
                    if attempts[job.id] <= runner.max_retries:
                        queue.insert(0, job)
                        continue
                    out = {
                        "id": job.id,
                        "ok": False,
                        "error": f"{WORKER_DIED} on each of {attempts[job.id]} attempts "
                        "(killed, out of memory, or a crash inside Drake)",
                    }
                finished(Outcome(**out, attempts=attempts[job.id]))
    finally:
        for ex in slots:
            ex.shutdown(wait=False, cancel_futures=True)


def ray_init(runner: Runner) -> None:
    """Connects to ``runner.ray_address``, or starts a local Ray runtime with
    ``runner.workers`` CPUs (all when 0), without the dashboard or usage reports. A
    runtime already connected (a test's, or a caller's) is kept."""
    try:
        import ray
    except ModuleNotFoundError as e:
        raise UsageError(
            "--ray needs Ray: install the extra with .venv/bin/pip install -e '.[ray]'"
        ) from e

    if ray.is_initialized():
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if runner.ray_address:
        try:
            ray.init(address=runner.ray_address, log_to_driver=False)
        except ConnectionError as e:
            raise UsageError(
                f"--ray-address {runner.ray_address}: no Ray cluster answers there ({e}); "
                "start one with 'ray start --head' or give its HOST:PORT"
            ) from e
    else:
        ray.init(
            num_cpus=runner.workers or None,
            include_dashboard=False,
            log_to_driver=False,
            _node_ip_address="127.0.0.1",
        )


def _run_ray(jobs, work, setup, key, shared, runner: Runner, finished) -> None:
    """Ray tasks with ``max_retries`` (Ray reruns a task whose worker died); the shared
    inputs go to the object store once."""
    ray_init(runner)  # first: it says what to do when Ray is missing
    import ray
    from ray.exceptions import RayTaskError

    task = ray.remote(
        num_cpus=runner.cpus_per_job, max_retries=runner.max_retries, retry_exceptions=False
    )(_ray_call)
    shared_ref = ray.put(shared)
    running = {task.remote(work, setup, key, [shared_ref], j.id, j.payload): j for j in jobs}
    while running:
        # Whatever is ready within a moment, in one call (one call per result would cost
        # the driver O(jobs) each time).
        done, _ = ray.wait(list(running), num_returns=len(running), timeout=0.2)
        for ref in done:
            job = running.pop(ref)
            try:
                out = ray.get(ref)
                attempts = None  # Ray does not say how many runs a retried task took
            except RayTaskError as e:  # not expected: _call catches work's exceptions
                out = {"id": job.id, "ok": False, "error": str(e)}
                attempts = None
            except ray.exceptions.RayError as e:  # the worker (or its node) died each time
                first = str(e).strip().splitlines()[0] if str(e).strip() else ""
                out = {
                    "id": job.id,
                    "ok": False,
                    "error": f"{WORKER_DIED} on each of {runner.max_retries + 1} attempts "
                    f"({type(e).__name__}: {first})",
                }
                attempts = runner.max_retries + 1
            finished(Outcome(**out, attempts=attempts))
