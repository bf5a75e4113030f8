"""A non-editable install works without the source tree: ``hiergrasp evaluate`` runs the
experiments from the installed package, finds its data (``models/``, the real-frame
targets) inside it and writes results to the working directory.

The wheel is built from a copy of the sources (nothing is written into the checkout) and
installed with ``--no-deps`` into a folder; the heavy dependencies come from this
interpreter's site-packages, read with ``python -S`` so that no ``.pth`` file (an editable
install of this checkout) puts the source tree back on the path.
"""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "setup.py", "README.md", "drake_hiergrasp", "models")


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    """{"target": the install folder, "env": the environment to run it with, "cwd": a
    fresh working directory}."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in SOURCES:
        s = REPO / name
        if s.is_dir():
            shutil.copytree(s, src / name, ignore=ignore)
        else:
            shutil.copy2(s, src / name)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    wheels = tmp / "wheels"
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(src)],
        check=True,
        cwd=tmp,
    )
    (wheel,) = wheels.glob("drake_hiergrasp-*.whl")
    target = tmp / "site"
    subprocess.run([*pip, "install", "--no-deps", "--target", str(target), str(wheel)], check=True)
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = os.pathsep.join([str(target), *sorted(deps)])
    env["DRAKE_HIERGRASP_CACHE"] = str(tmp / "cache")
    env.pop("DRAKE_HIERGRASP_MODELS", None)
    cwd = tmp / "work"
    cwd.mkdir()
    return {"target": target, "env": env, "cwd": cwd}


def _run(installed: dict, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -S <target>/bin/hiergrasp args`` in the fresh working directory."""
    script = installed["target"] / "bin" / "hiergrasp"
    return subprocess.run(
        [sys.executable, "-S", str(script), *args],
        cwd=installed["cwd"],
        env=installed["env"],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.slow
def test_installed_package_imports_from_the_install_and_finds_its_data(installed):
    code = (
        "import json, drake_hiergrasp, drake_hiergrasp.experiments.real_frames as rf;"
        "from drake_hiergrasp.paths import MODELS_DIR;"
        "from drake_hiergrasp.robot.r2 import R2_URDF;"
        "from drake_hiergrasp.scene.objects import load_object_set;"
        "from drake_hiergrasp.experiments.common import commit;"
        "print(json.dumps({'package': drake_hiergrasp.__file__, 'models': str(MODELS_DIR),"
        " 'urdf': R2_URDF.is_file(), 'novel': len(load_object_set('novel')),"
        " 'marked': len(rf.marked_targets()), 'commit': commit()}))"
    )
    out = subprocess.run(
        [sys.executable, "-S", "-c", code],
        cwd=installed["cwd"],
        env=installed["env"],
        capture_output=True,
        text=True,
        check=True,
    )
    info = json.loads(out.stdout.strip().splitlines()[-1])
    target = str(installed["target"])
    assert info["package"].startswith(target), info
    assert info["models"].startswith(target), info
    assert info["urdf"] and info["novel"] == 10 and info["marked"] > 0, info
    assert info["commit"] == "unknown"  # not a git checkout's file


@pytest.mark.slow
def test_installed_hiergrasp_evaluate_help_and_a_tiny_run(installed, small_dataset):
    r = _run(installed, "evaluate", "--help")
    assert r.returncode == 0, r.stderr
    for name in ("cv", "compare", "trials", "real-frames"):
        assert name in r.stdout
    r = _run(installed, "evaluate", "cv", "--help")
    assert r.returncode == 0, r.stderr
    assert "usage: hiergrasp evaluate cv" in r.stdout and "--dataset" in r.stdout
    for name in ("compare", "trials", "cuboid-errors", "layer-mapping", "real-frames"):
        r = _run(installed, "evaluate", name, "--help")
        assert r.returncode == 0 and f"hiergrasp evaluate {name}" in r.stdout, r.stderr
    r = _run(installed, "evaluate", "no-such-experiment")
    assert r.returncode == 2 and "no experiment 'no-such-experiment'" in r.stderr

    # Table I on the small dataset: results land in ./experiments/results of the cwd.
    r = _run(installed, "evaluate", "cv", "--dataset", str(small_dataset))
    assert r.returncode == 0, r.stderr[-2000:]
    res_dir = installed["cwd"] / "experiments" / "results"
    res = json.loads((res_dir / "cross_validation.json").read_text())
    assert set(res["per_object"]) == {"maxwell_can", "blue_jar", "redtea_box", "tazo_box"}
    for t in ("cylinder", "cuboid"):
        assert 0 < res["average"][t]["thumb_tip"] < 0.2
    assert res["commit"] == "unknown"
    assert res["command"].startswith("hiergrasp evaluate cv --dataset")
    assert not list(installed["target"].rglob("cross_validation.json"))
