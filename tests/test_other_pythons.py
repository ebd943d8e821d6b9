"""The same FMUs in fmpy on other Python versions: bit-identical outputs (issue 20, item 2).

Each other CPython this machine has (pyenv's 3.10, 3.12, 3.13, or ``pythonX.Y`` on the PATH) gets a
fresh venv with fmpy and numpy from PyPI, and simulates all five FMUs for 0.5 s; the last outputs,
as float hex, must equal this Python's.  (Python 3.12 made float ``sum()`` compensated: the
differentiator's outputs differed by 3.6e-11 until its dot products added left to right.)  A
version the machine does not have, or a venv that cannot install fmpy, is skipped with the reason.
"""

from __future__ import annotations

import glob
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ftq_fmu.fmu.build import build

pytestmark = pytest.mark.slow

SCRIPT = """
import json, sys
from fmpy import read_model_description, simulate_fmu
out = {}
for path in sys.argv[1:]:
    md = read_model_description(path)
    names = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    res = simulate_fmu(path, stop_time=0.5, output_interval=1e-3, output=names)
    out[md.coSimulation.modelIdentifier] = {n: [float(x).hex() for x in res[n][-3:]] for n in names}
print(json.dumps(out))
"""


def interpreter(version: str) -> str | None:
    """A working ``python<version>``: pyenv's, else one on the PATH."""
    root = os.environ.get("PYENV_ROOT") or str(Path.home() / ".pyenv")
    found = sorted(glob.glob(f"{root}/versions/{version}.*/bin/python{version}"))
    candidates = [*found, shutil.which(f"python{version}")]
    for exe in filter(None, candidates):
        ok = subprocess.run([exe, "-c", "import sys, venv; print(sys.version)"], capture_output=True, text=True)
        if ok.returncode == 0 and ok.stdout.startswith(version):
            return exe
    return None


@pytest.fixture(scope="module")
def fmus():
    return [str(p) for p in build()]


def outputs(python: str, fmus: list[str], cwd: Path) -> dict:
    proc = subprocess.run([python, "-c", SCRIPT, *fmus], capture_output=True, text=True, cwd=cwd, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("version", ["3.10", "3.12", "3.13"])
def test_fmus_give_the_same_bits_in_another_python(fmus, version, tmp_path_factory):
    if version == f"{sys.version_info.major}.{sys.version_info.minor}":
        pytest.skip("this is the reference Python")
    exe = interpreter(version)
    if exe is None:
        pytest.skip(f"no Python {version} on this machine (pyenv or PATH)")
    venv = tmp_path_factory.mktemp(f"py{version}") / "venv"
    subprocess.run([exe, "-m", "venv", str(venv)], check=True, capture_output=True)
    python = str(venv / "bin" / "python")
    pip = subprocess.run([python, "-m", "pip", "install", "-q", "fmpy", "numpy"], capture_output=True, text=True)
    if pip.returncode != 0:
        pytest.skip(f"cannot install fmpy and numpy for Python {version}: {pip.stderr.strip()[-300:]}")
    work = tmp_path_factory.mktemp("work")
    theirs = outputs(python, fmus, work)
    ours = outputs(sys.executable, fmus, work)
    assert sorted(theirs) == sorted(ours) and len(ours) == len(fmus)  # every FMU built
    differ = {fmu: [n for n in ours[fmu] if ours[fmu][n] != theirs[fmu][n]] for fmu in ours}
    assert not any(differ.values()), f"Python {version} gives other bits: {differ}"
