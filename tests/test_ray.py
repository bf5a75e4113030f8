"""The experiments' jobs on Ray (``drake_hiergrasp.jobs``), with real grasp trials.

Ray must stay on loopback: left to itself it binds to the machine's interface address.
Every Ray process of these tests runs inside a private network namespace the test creates
(``unshare -n``, root), where loopback is the only interface, and the only address ever
given to Ray is 127.0.0.1. The processes a test started are found by a marker in their
environment and ended by their ids (never ``ray stop``, which ends every Ray process on
the machine).
"""

import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent
TIMING = ("wall_time", "perception_time", "realtime_factor", "html")
"""Trial result fields that measure the machine, not the trial (and the recording's path,
which names the run's folder)."""


@pytest.fixture(scope="module")
def netns():
    """Skips (fails in CI) where a private network namespace cannot be made."""
    ok = shutil.which("unshare") and shutil.which("ip")
    if ok:
        r = subprocess.run(
            ["unshare", "-n", "bash", "-c", "ip link set lo up"], capture_output=True
        )
        ok = r.returncode == 0
    if not ok:
        assert not os.environ.get("CI"), "CI runs as root with unshare and ip (iproute2)"
        pytest.skip("needs root, unshare and ip for a private network namespace")
    if importlib.util.find_spec("ray") is None:
        assert not os.environ.get("CI"), "ray is missing in CI (the [test] extra installs it)"
        pytest.skip("ray is not installed (pip install -e '.[test]')")


def _marked(mark: str) -> list[int]:
    """Ids of the processes whose environment holds ``HIERGRASP_RAY_TEST=mark``."""
    pids = []
    needle = f"HIERGRASP_RAY_TEST={mark}".encode()
    for p in Path("/proc").iterdir():
        if not p.name.isdigit() or int(p.name) == os.getpid():
            continue
        try:
            if needle in (p / "environ").read_bytes().split(b"\0"):
                pids.append(int(p.name))
        except OSError:
            continue
    return pids


def _title(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
    except OSError:
        return ""


def _stat(pid: int) -> tuple[int, int] | None:
    """(parent id, start time) of a process, None when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return int(fields[1]), int(fields[19])
    except (OSError, IndexError, ValueError):
        return None


def _tree(pids: set[int]) -> dict[int, int]:
    """``pids`` and all their descendants, {pid: start time} (Ray's agents overwrite their
    environment with their process titles, so only their parents carry the marker)."""
    stats = {int(p.name): _stat(int(p.name)) for p in Path("/proc").iterdir() if p.name.isdigit()}
    tree = {p for p in pids if stats.get(p)}
    while True:
        more = {c for c, st in stats.items() if st and st[0] in tree} - tree
        if not more:
            return {p: stats[p][1] for p in tree}
        tree |= more


def _end(mark: str) -> None:
    """Ends the processes this test started, by id (and start time, so that a reused id is
    never hit): SIGTERM, then SIGKILL."""
    seen: dict[int, int] = {}
    for sig in (signal.SIGTERM, signal.SIGKILL):
        seen |= _tree(set(_marked(mark)))
        alive = [p for p, t in seen.items() if (_stat(p) or (0, None))[1] == t]
        for pid in alive:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.time() + 10
        while time.time() < deadline and any(
            (_stat(p) or (0, None))[1] == t for p, t in seen.items()
        ):
            time.sleep(0.2)


def _in_netns(script: str, mark: str, **kw) -> subprocess.Popen:
    env = dict(os.environ, HIERGRASP_RAY_TEST=mark, RAY_USAGE_STATS_ENABLED="0")
    return subprocess.Popen(
        ["unshare", "-n", "bash", "-c", "set -e\nip link set lo up\n" + script],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kw,
    )


def _trials_args(small_dataset, small_models, out: Path) -> list[str]:
    """Four short trials (2 novel objects x 2 methods, 1.5 simulated seconds each)."""
    return [
        "evaluate",
        "trials",
        "--dataset",
        str(small_dataset),
        "--models-dir",
        str(Path(small_models["cuboid"]).parent),
        "--trials-per-object",
        "1",
        "--max-time",
        "1.5",
        "--html-dir",
        str(out / "html"),
        "--out",
        str(out),
    ]


def _trial_results(out: Path) -> dict:
    res = json.loads((out / "grasp_trials.json").read_text())
    return {
        f"{j['object']}/{j['method']}/{j['trial']}": {
            k: v for k, v in j["result"].items() if k not in TIMING
        }
        for j in res["trial_results"]
    }


def _outcomes(out: Path) -> list[dict]:
    lines = (out / "grasp_trials.jsonl").read_text().splitlines()
    return [json.loads(x) for x in lines[1:]]


@pytest.mark.slow
def test_ray_local_gives_the_local_pool_results(netns, small_dataset, small_models, tmp_path):
    from drake_hiergrasp.cli import main

    pool = tmp_path / "pool"
    assert main([*_trials_args(small_dataset, small_models, pool), "--workers", "2"]) == 0
    ray_out = tmp_path / "ray"
    mark = uuid.uuid4().hex
    args = " ".join(_trials_args(small_dataset, small_models, ray_out))
    proc = _in_netns(
        f"{BIN / 'python'} -m drake_hiergrasp.cli {args} --ray --workers 2", mark, cwd=tmp_path
    )
    try:
        log, _ = proc.communicate(timeout=400)
    finally:
        _end(mark)
    assert proc.returncode == 0, log[-3000:]
    a, b = _trial_results(pool), _trial_results(ray_out)
    assert len(a) == 4 and a == b  # the same trials, the same outcomes, to the last digit
    assert json.loads((ray_out / "grasp_trials.json").read_text())["ran_on"] == "ray (local)"


@pytest.mark.slow
def test_two_node_cluster_survives_a_killed_worker(netns, small_dataset, small_models, tmp_path):
    """A head and a worker node on 127.0.0.1, one CPU each; a worker process is killed
    while it runs a trial; every trial is recorded once, on both nodes."""
    out = tmp_path / "cluster"
    mark = uuid.uuid4().hex
    temp = tempfile.mkdtemp(prefix="ray")  # short: Ray's socket paths must fit
    ray = BIN / "ray"
    start = "--num-cpus=1 --disable-usage-stats"
    args = " ".join(_trials_args(small_dataset, small_models, out))
    script = f"""
{ray} start --head --port=6380 --include-dashboard=false --temp-dir={temp} {start}
{ray} start --address=127.0.0.1:6380 {start}
{BIN / "python"} -m drake_hiergrasp.cli {args} --ray-address 127.0.0.1:6380
"""
    proc = _in_netns(script, mark, cwd=tmp_path)
    killed = None
    try:
        # Kill a worker once it has been running a trial for a second.
        deadline = time.time() + 300
        running_since: dict[int, float] = {}
        while killed is None and proc.poll() is None and time.time() < deadline:
            for pid in _marked(mark):
                if _title(pid).startswith("ray::_ray_call"):
                    t0 = running_since.setdefault(pid, time.time())
                    if time.time() - t0 > 1.0:
                        os.kill(pid, signal.SIGKILL)
                        killed = pid
                        break
            time.sleep(0.1)
        log, _ = proc.communicate(timeout=400)
    finally:
        _end(mark)
        shutil.rmtree(temp, ignore_errors=True)
    assert proc.returncode == 0, log[-3000:]
    assert "Local node IP: 127.0.0.1" in log
    assert killed is not None, "no trial was seen running"
    outcomes = _outcomes(out)
    ids = [o["id"] for o in outcomes]
    assert len(ids) == 4 and len(set(ids)) == 4  # every trial once
    assert all(o["ok"] for o in outcomes), [o["error"] for o in outcomes]
    assert len({o["node"] for o in outcomes}) == 2  # tasks ran on both nodes
    assert killed not in {o["pid"] for o in outcomes}  # the killed run was run again
    res = json.loads((out / "grasp_trials.json").read_text())
    assert len(res["trial_results"]) == 4


_BUILD = """
import dataclasses, sys
from drake_hiergrasp.dataset.generate import generate, small_config, without_realism
from drake_hiergrasp.jobs import Runner
if __name__ == "__main__":
    cfg = dataclasses.replace(
        without_realism(small_config()), records_per_object=1, clutter_per_type=1,
        novel_per_object=0,
    )
    mode, path = sys.argv[1], sys.argv[2]
    runner = None if mode == "here" else Runner(workers=2, ray=(mode == "ray"))
    generate(cfg, path, progress=False, runner=runner)
"""


@pytest.mark.slow
def test_dataset_records_are_the_same_here_on_local_workers_and_on_ray(netns, tmp_path):
    import numpy as np

    from drake_hiergrasp.dataset.store import GraspDataset

    script = tmp_path / "build.py"
    script.write_text(_BUILD)
    py = BIN / "python"
    for mode in ("here", "pool"):
        subprocess.run([py, str(script), mode, str(tmp_path / f"{mode}.h5")], check=True)
    mark = uuid.uuid4().hex
    proc = _in_netns(f"{py} {script} ray {tmp_path / 'ray.h5'}", mark)
    try:
        log, _ = proc.communicate(timeout=400)
    finally:
        _end(mark)
    assert proc.returncode == 0, log[-3000:]
    ds = {m: GraspDataset.open(tmp_path / f"{m}.h5") for m in ("here", "pool", "ray")}
    assert len(ds["here"]) == len(ds["pool"]) == len(ds["ray"]) == 6
    for i in range(6):
        h, p, r = (ds[m][i] for m in ("here", "pool", "ray"))
        assert h.record_id == p.record_id == r.record_id
        # Ray and the local workers: the same records, to the bit.
        assert np.array_equal(p.q, r.q) and np.array_equal(p.p_CT, r.p_CT)
        assert np.array_equal(p.frame.color, r.frame.color)
        assert np.array_equal(p.frame.depth, r.frame.depth, equal_nan=True)
        # This process: the same records too (each from a cold IK start).
        assert np.array_equal(h.frame.color, p.frame.color)
        assert np.array_equal(h.q, p.q) and np.array_equal(h.p_CT, p.p_CT)
