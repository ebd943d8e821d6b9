"""A plain (not editable) install: the package builds what it needs into a per-user cache, safely.

The package is installed with pip from a copy of the checkout into a folder of its own and run
with that folder first on PYTHONPATH, from a working folder that holds nothing: four first runs
start at once and share one cache.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ftq_fmu.systems import REPO
from sspmaster.timeseries import TimeSeries


def _copy_checkout(dest: Path) -> Path:
    files = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    for f in files:
        if (REPO / f).is_file():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / f, dest / f)
    return dest


@pytest.mark.slow
def test_installed_package_builds_into_a_cache_and_four_first_runs_share_it(tmp_path):
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs the git checkout to copy")
    source = _copy_checkout(tmp_path / "source")
    target = tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target)]
    subprocess.run([*pip, str(source)], check=True, capture_output=True, text=True)
    assert (target / "ftq_fmu" / "_data" / "ssp" / "systems" / "system.ssd").is_file()
    cache = tmp_path / "cache"
    env = {k: v for k, v in os.environ.items() if k not in ("FTQ_FMU_DIR", "FTQ_CACHE_DIR", "FTQ_BUILD_DIR")}
    env.update(PYTHONPATH=str(target), FTQ_CACHE_DIR=str(cache))
    work = tmp_path / "work"
    work.mkdir()
    where = subprocess.run(
        [sys.executable, "-c", "import ftq_fmu.paths as p; print(p.PACKAGE, p.CHECKOUT)"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert where == [str(target / "ftq_fmu"), "None"]
    cmd = [sys.executable, "-m", "ftq_fmu", "system.ssp", "--stop", "0.2", "-q"]
    procs = [
        subprocess.Popen(
            [*cmd, "-o", f"out{i}.csv"], cwd=work, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for i in range(4)
    ]
    outcomes = [(p.wait(timeout=900), p.stderr.read()) for p in procs]
    for rc, err in outcomes:
        assert rc == 0, err
    runs = [TimeSeries.from_csv(work / f"out{i}.csv") for i in range(4)]
    for r in runs[1:]:
        np.testing.assert_array_equal(r.data, runs[0].data)
    built = list(cache.glob("*/fmus/FtqPlant.fmu")) + list(cache.glob("*/ssp/system.ssp"))
    assert len(built) == 2, built
    assert sorted(p.name for p in work.iterdir()) == [f"out{i}.csv" for i in range(4)]  # nothing else written
    assert not list(cache.rglob("*.tmp"))

    # the README's quick start from that empty folder, with the installed command for master/run.py
    # (short runs: the paths and the builds are what is checked here)
    import re
    import shlex

    text = (REPO / "README.md").read_text()
    block = re.search(r"## Quick start\n\n```bash\n(.*?)```", text, flags=re.S).group(1)
    for line in block.splitlines():
        args = shlex.split(line, comments=True)
        if args[:2] == ["python", "master/run.py"]:
            args = [sys.executable, "-m", "ftq_fmu", *args[2:]]
            if "--stop" not in args:
                args += ["--stop", "0.2"]
        elif args[:2] == ["python", "-m"]:
            args = [sys.executable, *args[1:]]
        proc = subprocess.run(args, cwd=work, env=env, capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, f"{line}\n{proc.stderr[-2000:]}"
