"""The lint step of CI, as a test: ``ruff check`` and ``ruff format --check`` over the
repository (configured in ``pyproject.toml``). ``.ci/run`` runs the README's test command
and nothing else, so this is where the lint runs."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ruff() -> list[str]:
    if importlib.util.find_spec("ruff") is None:
        assert not os.environ.get("CI"), "ruff is missing in CI (the [test] extra installs it)"
        pytest.skip("ruff is not installed (pip install -e '.[test]')")
    return [sys.executable, "-m", "ruff"]


@pytest.mark.parametrize("command", [["check"], ["format", "--check"]], ids=["check", "format"])
def test_ruff(ruff, command):
    r = subprocess.run(
        [*ruff, *command, "--no-cache", "."], cwd=REPO, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stdout + r.stderr
