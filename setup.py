"""Build hook: ships ``models/`` (the R2 URDF, object sets, scenarios, controller defaults)
inside the wheel as ``drake_hiergrasp/models``, so a non-editable install finds them
(``drake_hiergrasp.paths``). Everything else is configured in ``pyproject.toml``."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPyWithModels(build_py):
    """``build_py`` that also copies the repository's ``models/`` into the package."""

    def run(self) -> None:
        super().run()
        src = Path(__file__).resolve().parent / "models"
        if src.is_dir() and not self.editable_mode:
            dst = Path(self.build_lib) / "drake_hiergrasp" / "models"
            shutil.copytree(src, dst, dirs_exist_ok=True)


setup(cmdclass={"build_py": BuildPyWithModels})
