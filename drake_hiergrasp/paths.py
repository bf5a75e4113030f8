"""Where the package finds its data (``models/``) and keeps generated files (a cache)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def _models_dir() -> Path:
    """``$DRAKE_HIERGRASP_MODELS``, else the copy a wheel carries inside the package (a
    non-editable install), else the source checkout's ``models/``."""
    if "DRAKE_HIERGRASP_MODELS" in os.environ:
        return Path(os.environ["DRAKE_HIERGRASP_MODELS"])
    installed = Path(__file__).resolve().parent / "models"
    return installed if installed.is_dir() else REPO_ROOT / "models"


MODELS_DIR = _models_dir()


def cache_dir(*parts: str) -> Path:
    """A folder for generated, re-creatable files (textures, meshes); created on demand.

    ``$DRAKE_HIERGRASP_CACHE`` overrides the default ``~/.cache/drake_hiergrasp``.
    """
    root = Path(os.environ.get("DRAKE_HIERGRASP_CACHE", Path.home() / ".cache" / "drake_hiergrasp"))
    path = root.joinpath(*parts)
    path.mkdir(parents=True, exist_ok=True)
    return path
