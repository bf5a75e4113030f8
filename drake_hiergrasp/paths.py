"""Where the package finds its data (``models/``) and keeps generated files (a cache)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = Path(os.environ.get("DRAKE_HIERGRASP_MODELS", REPO_ROOT / "models"))


def cache_dir(*parts: str) -> Path:
    """A folder for generated, re-creatable files (textures, meshes); created on demand.

    ``$DRAKE_HIERGRASP_CACHE`` overrides the default ``~/.cache/drake_hiergrasp``.
    """
    root = Path(os.environ.get("DRAKE_HIERGRASP_CACHE", Path.home() / ".cache" / "drake_hiergrasp"))
    path = root.joinpath(*parts)
    path.mkdir(parents=True, exist_ok=True)
    return path
