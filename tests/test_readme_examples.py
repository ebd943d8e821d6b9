"""The commands the README and docs/ show, run as written, from a folder of their own: the user guide's
"Running systems", the README's quick start, the engine page's and the paper page's, the sweeps'
and the tuner's.  ``test_every_command_shown_is_run`` checks that each command shown anywhere is run
here, by the recipes' test, or by the test ``ELSEWHERE`` names.

The folder links what the examples name (``master/``, ``ssp/``, ``fmus/``, ``sweeps/``,
``system.ssp``) into the checkout, so the outputs (``out.csv``, ``out.png``, ``results/``) land
there, not in the tree.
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

GUIDE, SECTION = REPO / "docs" / "guide.md", "## Running systems"


def _section(path: Path = GUIDE, section: str = SECTION) -> str:
    text = path.read_text()
    body = text[text.index(section) :]
    end = body.find("\n## ", len(section))
    return body if end < 0 else body[:end]


def _lines(block: str) -> list[str]:
    return [line.strip() for line in block.splitlines() if line.strip()]


def commands() -> list[str]:
    """The user guide's "Running systems" examples, in order."""
    return _lines(re.search(r"```bash\n(.*?)```", _section(), flags=re.S).group(1))


def _bare(cmd: str) -> str:
    """A command without its comment and extra spaces: how two pages showing it compare."""
    return " ".join(shlex.split(cmd, comments=True))


def shown() -> dict[str, str]:
    """{bare command: the page showing it} for every line of every bash block of the README and docs/."""
    out = {}
    for page in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        for block in re.findall(r"```bash\n(.*?)```", page.read_text(), flags=re.S):
            if "\\\n" in block or "$(" in block:  # a multi-line recipe (docs/fmus.md): test_readme_hosts
                continue
            for line in _lines(block):
                out.setdefault(_bare(line), page.name)
    return out


#: commands shown that a test of their own runs (its name, and why not here), as ``_bare`` gives them
_ELSEWHERE = {
    "pip install -e . && python master/run.py system.ssp": "test_install.py: a plain pip install and first runs",
    'pip install -e ".[test]" && python -m pytest': ".ci/run: CI runs exactly this on a clean clone",
    "ftq-figures --out results/figures": "test_experiments.py: build_all, what ftq-figures runs, every figure",
    "ftq-sweep sweeps/alpha_mu.toml --out results/alpha_mu": "test_sweep.py: the specs' cases; tune_gains runs",
    "ftq-tune --m all --mu 0.02 --alpha 40 --ssv ssp/parameters/differentiator.ssv": (
        "test_tuner.py: the --ssv outputs (it would rewrite the committed parameter set)"
    ),
    "ftq-sweep sweeps/noise_mc.toml --scheduler tcp://HOST:8786": (
        "test_sweep.py: the Dask executor on a LocalCluster (HOST is the user's scheduler)"
    ),
}
ELSEWHERE = {_bare(cmd): why for cmd, why in _ELSEWHERE.items()}

#: commands run here beyond the guide's block: the README's quick start and the other pages'
OTHERS = [
    cmd
    for cmd in shown()
    if cmd not in ELSEWHERE and cmd not in {_bare(c) for c in commands()} and not cmd.startswith("fmpy ")
]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    fmus = build()
    work = tmp_path_factory.mktemp("readme_examples")
    for name in ("master", "ssp"):
        (work / name).symlink_to(REPO / name)
    (work / "fmus").symlink_to(fmus[0].parent)  # where the tests build (FTQ_BUILD_DIR)
    (work / "sweeps").symlink_to(REPO / "sweeps")
    (work / "system.ssp").symlink_to(ensure_system(REPO / "system.ssp"))
    return work


def _env() -> dict:
    return {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}


EXAMPLES = 13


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


def test_every_command_shown_is_run():
    """Each command of the README and docs/ is the guide's, run here, or named in ELSEWHERE; every
    ELSEWHERE entry is still shown (no stale entries)."""
    every = shown()
    assert set(ELSEWHERE) <= set(every), set(ELSEWHERE) - set(every)
    for name in {why.split(":")[0] for why in ELSEWHERE.values()}:
        assert (REPO / "tests" / name).exists() or name == ".ci/run" and (REPO / ".ci" / "run").exists(), name
    assert len(OTHERS) >= 8, OTHERS  # the README's quick start, ENGINE.md's, paper.md's, the sweeps', the tuner's


@pytest.mark.slow
@pytest.mark.parametrize("cmd", OTHERS)
def test_other_page_command(workdir, cmd):
    args = shlex.split(cmd)
    args[0] = sys.executable if args[0] == "python" else args[0]
    proc = subprocess.run(args, cwd=workdir, env=_env(), capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"{cmd}\n{proc.stderr[-3000:]}"
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_python_api_example(workdir):
    code = re.search(r"```python\n(.*?)```", _section(), flags=re.S).group(1)
    proc = subprocess.run([sys.executable, "-c", code], cwd=workdir, env=_env(), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    x, t_end, rms, wall, noisy_max = (float(v) for v in proc.stdout.split())
    assert t_end == 20.0 and rms < 1e-2 and wall > 0
    assert 0 < noisy_max < 1e-2  # the noise experiment's criterion, on every channel
