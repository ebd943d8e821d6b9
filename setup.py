"""Build hook: the installed package carries the SSP sources as package data (``ftq_fmu/_data/ssp``).

In a checkout they stay in ``ssp/`` (``ftq_fmu.paths``); a ``pip install .`` copies them into the
package, so an installed ftq-fmu builds its FMUs and archives from them, into a per-user cache.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

SOURCES = ("systems", "parameters", "scenarios")


class BuildPyWithSspSources(build_py):
    def run(self):
        super().run()
        root = Path(__file__).resolve().parent / "ssp"
        dest = Path(self.build_lib) / "ftq_fmu" / "_data" / "ssp"
        for sub in SOURCES:
            shutil.copytree(root / sub, dest / sub, dirs_exist_ok=True)


setup(cmdclass={"build_py": BuildPyWithSspSources})
