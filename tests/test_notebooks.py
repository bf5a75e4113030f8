"""The notebooks run headless, top to bottom, on the small dataset."""

import os
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def test_notebooks_are_current():
    tool = Path(__file__).resolve().parents[1] / "tools" / "write_notebooks.py"
    assert subprocess.run([sys.executable, str(tool), "--check"]).returncode == 0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["01_hierarchical_features.ipynb", "02_grasp_trial.ipynb"])
def test_notebook_executes(name, small_dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("HIERGRASP_DATASET", str(small_dataset))
    monkeypatch.setenv("HIERGRASP_NOTEBOOK_OUT", str(tmp_path))
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    outputs = "".join(
        o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
    )
    if name.startswith("02"):
        assert "success" in outputs and (tmp_path / "trial.html").stat().st_size > 10_000
    else:
        assert (tmp_path / "feature_tree.png").exists() and " cm" in outputs
    assert os.environ["HIERGRASP_DATASET"] == str(small_dataset)
