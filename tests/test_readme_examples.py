"""The README's "Running systems" examples, run as written, from a folder of their own.

The folder links what the examples name (``master/``, ``ssp/``, ``fmus/``, ``system.ssp``) into
the checkout, so the outputs (``out.csv``, ``out.png``, ``results/``) land there, not in the tree.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from ftq_fmu.fmu.build import build
from ftq_fmu.systems import REPO, ensure_system

SECTION = "## Running systems"


def _section() -> str:
    text = (REPO / "README.md").read_text()
    body = text[text.index(SECTION) :]
    return body[: body.index("\n## ", len(SECTION))]


def commands() -> list[str]:
    block = re.search(r"```bash\n(.*?)```", _section(), flags=re.S).group(1)
    return [line.strip() for line in block.splitlines() if line.strip()]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    fmus = build()
    work = tmp_path_factory.mktemp("readme_examples")
    for name in ("master", "ssp"):
        (work / name).symlink_to(REPO / name)
    (work / "fmus").symlink_to(fmus[0].parent)  # where the tests build (FTQ_BUILD_DIR)
    (work / "system.ssp").symlink_to(ensure_system(REPO / "system.ssp"))
    return work


def _env() -> dict:
    return {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}


EXAMPLES = 11


def test_the_examples_are_there():
    assert len(commands()) == EXAMPLES


@pytest.mark.slow
@pytest.mark.parametrize("index", range(EXAMPLES))
def test_running_systems_example(workdir, index):
    cmd = commands()[index]
    args = shlex.split(cmd, comments=True)
    args[0] = sys.executable if args[0] == "python" else args[0]
    proc = subprocess.run(args, cwd=workdir, env=_env(), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{cmd}\n{proc.stderr[-3000:]}"
    assert "warning" not in proc.stderr and "Traceback" not in proc.stderr
    if "--plot out.png" in cmd:
        assert (workdir / "out.png").stat().st_size > 10_000 and (workdir / "out.csv").is_file()
    if "--threads 2" in cmd:  # the FMUs it gives interpreters of their own step beside the others
        assert "stepped on 2 threads: " in proc.stdout and "*" in proc.stdout, proc.stdout


@pytest.mark.slow
def test_python_api_example(workdir):
    code = re.search(r"```python\n(.*?)```", _section(), flags=re.S).group(1)
    proc = subprocess.run([sys.executable, "-c", code], cwd=workdir, env=_env(), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    x, t_end, rms, wall, noisy_max = (float(v) for v in proc.stdout.split())
    assert t_end == 20.0 and rms < 1e-2 and wall > 0
    assert 0 < noisy_max < 1e-2  # the noise experiment's criterion, on every channel
