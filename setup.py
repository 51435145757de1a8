"""Build hook: ship the top-level ``conf/`` tree inside the wheel as ``mixdepth/conf`` (the configs stay at the top
of the repository; ``mixdepth.config`` finds the installed copy through importlib.resources). Everything else is
declared in pyproject.toml."""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildWithConfigs(build_py):
    """``build_py`` that also copies ``conf/**/*.yaml`` to ``<build>/mixdepth/conf``."""

    def run(self) -> None:
        super().run()
        source = Path(__file__).resolve().parent / "conf"
        if self.editable_mode or not source.is_dir():
            return  # an editable install reads the repository's conf/ directly
        target = Path(self.build_lib) / "mixdepth" / "conf"
        if target.exists():
            shutil.rmtree(target)
        shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


setup(cmdclass={"build_py": BuildWithConfigs})
