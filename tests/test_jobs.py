"""The job runner on one machine (``drake_hiergrasp.jobs``): in this process and in local
worker processes, with a worker killed mid-job, a job that raises, a results file and
``--resume``. The same runner on Ray is tested in ``test_ray.py``."""

import json
import os
import signal
import threading
import time

import pytest

from drake_hiergrasp.errors import UsageError
from drake_hiergrasp.jobs import WORKER_DIED, Job, Runner, probe, probe_setup, run_jobs


def _jobs(tmp_path, n=4, seconds=0.3, **extra):
    """``n`` probe jobs; ``extra`` overrides payload fields per job id."""
    return [
        Job(
            f"j{i}",
            {"id": f"j{i}", "seconds": seconds, "value": i, "pid_dir": str(tmp_path)}
            | extra.get(f"j{i}", {}),
        )
        for i in range(n)
    ]


def _kill_when_started(tmp_path, job_id: str, after: float = 0.2) -> threading.Thread:
    """Kills (SIGKILL) the worker that runs ``job_id`` once it has started."""

    def kill():
        pid_file = tmp_path / f"{job_id}.pid"
        deadline = time.time() + 60
        while not pid_file.exists() and time.time() < deadline:
            time.sleep(0.02)
        time.sleep(after)
        os.kill(int(pid_file.read_text()), signal.SIGKILL)

    t = threading.Thread(target=kill, daemon=True)
    t.start()
    return t


def test_inline_runs_every_job_with_its_setup_once(tmp_path):
    jobs = _jobs(tmp_path, seconds=0)
    out = run_jobs(jobs, probe, Runner(workers=0, progress=False), probe_setup, ("m",))
    assert list(out) == [j.id for j in jobs]
    assert [o.result["value"] for o in out.values()] == [0, 1, 2, 3]
    assert all(o.ok and o.pid == os.getpid() for o in out.values())
    # setup ran once for the four jobs (and got the shared inputs)
    assert {o.result["state"]["setups_in_this_process"] for o in out.values()} == {
        out["j0"].result["state"]["setups_in_this_process"]
    }
    assert out["j0"].result["state"]["shared"] == ["m"]


def test_pool_survives_a_killed_worker_and_records_a_raising_job(tmp_path):
    jobs = _jobs(tmp_path, n=5, seconds=1.0, j4={"raise": "bad input", "seconds": 0})
    results = tmp_path / "r.jsonl"
    killer = _kill_when_started(tmp_path, "j1")
    out = run_jobs(
        jobs,
        probe,
        Runner(workers=2, results=results, progress=False),
        probe_setup,
        ("m",),
        signature={"s": 1},
    )
    killer.join()
    assert list(out) == [f"j{i}" for i in range(5)]
    assert all(out[f"j{i}"].ok for i in range(4))
    assert out["j1"].attempts == 2  # killed once, run again in a fresh process
    assert out["j0"].attempts == 1
    assert (
        not out["j4"].ok and out["j4"].attempts == 1 and "ValueError: bad input" in out["j4"].error
    )
    # the state was built once per worker process: never twice in one process
    assert all(o.result["state"]["setups_in_this_process"] == 1 for o in out.values() if o.ok)
    lines = results.read_text().splitlines()
    assert json.loads(lines[0]) == {"signature": {"s": 1}}
    ids = [json.loads(line)["id"] for line in lines[1:]]
    assert sorted(ids) == sorted(out)  # every job once, as it arrived


def test_a_job_that_kills_its_worker_every_time_is_failed_with_the_reason(tmp_path):
    jobs = _jobs(tmp_path, n=2, seconds=0, j1={"seconds": 30})

    def kill_each_run():
        seen = set()
        deadline = time.time() + 60
        while len(seen) < 2 and time.time() < deadline:  # max_retries=1: two runs
            f = tmp_path / "j1.pid"
            if f.exists() and f.read_text() and int(f.read_text()) not in seen:
                pid = int(f.read_text())
                seen.add(pid)
                time.sleep(0.1)
                os.kill(pid, signal.SIGKILL)
            time.sleep(0.02)

    t = threading.Thread(target=kill_each_run, daemon=True)
    t.start()
    out = run_jobs(jobs, probe, Runner(workers=1, max_retries=1, progress=False))
    t.join()
    assert out["j0"].ok
    assert not out["j1"].ok and out["j1"].attempts == 2
    assert out["j1"].error.startswith(WORKER_DIED)


def test_resume_skips_finished_jobs_and_refuses_other_settings(tmp_path):
    results = tmp_path / "r.jsonl"
    jobs = _jobs(tmp_path, n=3, seconds=0, j2={"raise": "flaky"})
    first = run_jobs(
        jobs, probe, Runner(workers=0, results=results, progress=False), signature={"a": 1}
    )
    assert [o.ok for o in first.values()] == [True, True, False]
    # An interrupted run leaves a torn last line; resume ignores it.
    with results.open("a") as f:
        f.write('{"id": "j0", "ok": tr')
    jobs[2] = Job("j2", {"id": "j2", "value": 2})  # now it succeeds
    again = run_jobs(
        jobs,
        probe,
        Runner(workers=0, results=results, resume=True, progress=False),
        signature={"a": 1},
    )
    assert all(o.ok for o in again.values())
    assert again["j0"].pid == first["j0"].pid  # from the file, not run again
    lines = [json.loads(x) for x in results.read_text().splitlines()[1:]]
    assert sorted(x["id"] for x in lines) == ["j0", "j1", "j2"]  # each once
    with pytest.raises(UsageError, match="other settings"):
        run_jobs(jobs, probe, Runner(workers=0, results=results, resume=True), signature={"a": 2})


def test_job_ids_must_be_unique():
    with pytest.raises(ValueError, match="repeated: a"):
        run_jobs([Job("a", {}), Job("a", {})], probe, Runner(workers=0))


def test_a_failing_setup_is_each_jobs_error_not_a_dead_worker(tmp_path):
    jobs = _jobs(tmp_path, n=2, seconds=0)
    out = run_jobs(jobs, probe, Runner(workers=1, progress=False), _no_models, ())
    assert all(not o.ok and o.attempts == 1 for o in out.values())
    assert out["j0"].error == "setup failed: FileNotFoundError: no models in /nowhere"


def _no_models():
    raise FileNotFoundError("no models in /nowhere")
