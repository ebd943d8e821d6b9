"""The co-simulation master alone: ``sspmaster`` with only its own dependencies, no ``ftq_fmu``.

A virtual environment with no packages but the master's (fmpy and what fmpy imports, numpy,
defusedxml, lxml, tqdm; linked from this environment, nothing downloaded) runs ``python -m
sspmaster`` on the project's built system, whose FMUs carry what they need: the same CSV, byte for
byte, as the same command in this environment; the project cannot be imported there.
"""

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import sspmaster
from ftq_fmu.systems import build_system

#: the master's own dependencies (top-level import names), what fmpy imports with them
ENGINE_DEPENDENCIES = ("fmpy", "attr", "attrs", "numpy", "defusedxml", "lxml", "tqdm")


def engine_only_python(folder: Path) -> Path:
    """A venv in ``folder`` whose site holds links to the master and its dependencies only."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder / "venv")], check=True)
    site = folder / "site"
    site.mkdir()
    (site / "sspmaster").symlink_to(Path(sspmaster.__file__).parent)
    for name in ENGINE_DEPENDENCIES:
        package = Path(importlib.util.find_spec(name).origin).parent
        (site / name).symlink_to(package)
        libs = package.parent / f"{name}.libs"  # a wheel's bundled shared libraries (numpy's)
        if libs.is_dir():
            (site / libs.name).symlink_to(libs)
    python = folder / "venv" / "bin" / "python"
    [venv_site] = (folder / "venv" / "lib").glob("python3.*/site-packages")
    (venv_site / "engine.pth").write_text(f"{site}\n")
    return python


def test_the_master_runs_a_system_with_nothing_of_the_project(tmp_path):
    system = build_system("system")
    python = engine_only_python(tmp_path)
    probe = subprocess.run([str(python), "-c", "import ftq_fmu"], capture_output=True, text=True)
    assert probe.returncode == 1 and "No module named 'ftq_fmu'" in probe.stderr
    outputs = {}
    for name, exe in (("alone", str(python)), ("here", sys.executable)):
        out = tmp_path / f"{name}.csv"
        cmd = [exe, "-m", "sspmaster", str(system), "--stop", "0.5", "--no-progress", "-o", str(out)]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
        assert proc.returncode == 0, (name, proc.stderr[-2000:])
        assert "Traceback" not in proc.stderr
        outputs[name] = out.read_bytes()
    assert (
        outputs["alone"] == outputs["here"] and outputs["alone"].count(b"\n") == 1 + 501
    )  # the header, t = 0 .. 0.5 s
    assert outputs["alone"].startswith(b'"time","reference.X_d"')
    # the Python example of docs/ENGINE.md, in the master's environment alone
    page = (Path(__file__).resolve().parents[1] / "docs" / "ENGINE.md").read_text()
    example = re.search(r"```python\n(.*?)```", page, flags=re.S).group(1)
    shutil.copy(system, tmp_path / "system.ssp")
    proc = subprocess.run([str(python), "-c", example], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "reference.X_d" in proc.stdout
