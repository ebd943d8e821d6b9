"""FMUs you can hand to anyone (issue 20): self-contained, the same bits in every host.

Each FMU carries its interpreter (``resources/python``, ``ftq_fmu.fmu.interpreter``); the hosts:

- the C host (``hosts/fmi2_host.c``) on a machine with no Python at all (``c_host.without_python``);
- a Python host on the standard library alone (``hosts/stdlib_host.py`` under ``-I -S``: no numpy,
  no fmpy), in every CPython this machine has (pyenv's 3.10-3.13; the FMU then runs in that
  interpreter, not in its own);
- fmpy in this process, the reference.

Every comparison is exact (float hex, or ``==`` on the parsed 17-digit numbers).  The start-up
failures of the carried interpreter are each NULL from ``fmi2Instantiate`` with the cause logged.
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from builds import built
from c_host import (
    BARE_ENV,
    H,
    compile_c_host,
    host_args,
    python_installations,
    real_outputs,
    stdlib_host,
    unzip,
    without_python,
)
from fmpy import read_model_description, simulate_fmu

from ftq_fmu.fmu.build import SPECS, c_compiler

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler (cc) for the native loader and host")
STOP = 1.0


@pytest.fixture(scope="module")
def fmus(build_kind):
    return {p.stem: p for p in built(build_kind)}


@pytest.fixture(scope="module")
def unzipped(fmus, tmp_path_factory):
    root = tmp_path_factory.mktemp("fmus")
    return {name: (unzip(path, root / name), read_model_description(str(path))) for name, path in fmus.items()}


@pytest.fixture(scope="module")
def c_host(tmp_path_factory) -> Path:
    return compile_c_host(tmp_path_factory.mktemp("c_host") / "fmi2_host", c_compiler())


@pytest.fixture(scope="module")
def reference(fmus):
    """{FMU: the outputs fmpy gives in this process, rows of [t, outputs...]}."""
    out = {}
    for name, path in fmus.items():
        md = read_model_description(str(path))
        names = [v.name for v in real_outputs(md)]
        res = simulate_fmu(str(path), stop_time=STOP, output_interval=H, output=names)
        out[name] = np.column_stack([res["time"], *[res[n] for n in names]])
    return out


def parse(stdout: str, hexed: bool = False) -> np.ndarray:
    rows = [[float.fromhex(x) if hexed else float(x) for x in line.split(",")] for line in stdout.splitlines()]
    return np.array(rows)


def assert_same_bits(theirs: np.ndarray, ours: np.ndarray, label: str) -> None:
    assert theirs.shape == ours.shape, label
    differ = np.flatnonzero(np.any(theirs != ours, axis=0))
    worst = float(np.max(np.abs(theirs - ours)))
    assert differ.size == 0, f"{label}: columns {differ.tolist()} differ (largest difference {worst:.3g})"


def test_the_namespace_really_has_no_python(c_host):
    """The test machine as a colleague's: no python runs, and no libpython has content."""
    folders, files = python_installations()
    assert any("libpython" in f for f in files) or folders  # there was something to hide
    probe = "for f in $(ldconfig -p | grep -o '/[^ ]*libpython[^ ]*'); do test ! -s \"$f\"; done; ! python3 -c pass"
    proc = without_python(["bash", "-c", probe])
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.parametrize("name", sorted(SPECS))
def test_each_fmu_in_a_c_host_on_a_machine_with_no_python(unzipped, reference, c_host, name):
    """1 s of each FMU (its paper start values) in the C host with every Python hidden: the
    interpreter it carries runs it, and gives fmpy's outputs (the host's interpreter) bit for bit."""
    fmu_dir, md = unzipped[name]
    proc = without_python([str(c_host), *host_args(fmu_dir, md, STOP)])
    assert proc.returncode == 0, proc.stderr
    theirs = parse(proc.stdout)
    assert_same_bits(theirs, reference[name], name)
    if name == "FtqPlant":  # it moved: with zero thrust it falls (z down)
        assert theirs[-1, 1 + [v.name for v in real_outputs(md)].index("Z")] == pytest.approx(9.81 / 2, rel=1e-3)


def test_all_five_fmus_and_two_plants_in_one_process_with_no_python(unzipped, reference, c_host):
    """One C process, no Python on the machine: all five FMUs and a second plant instance, stepped
    together on one carried interpreter; each column as the FMU alone in fmpy (no shared state)."""
    order = [*sorted(SPECS), "FtqPlant"]
    args = [a for name in order for a in host_args(*unzipped[name], STOP)]
    proc = without_python([str(c_host), *args])
    assert proc.returncode == 0, proc.stderr
    theirs = parse(proc.stdout)
    ours = np.column_stack([reference[order[0]][:, :1], *[reference[n][:, 1:] for n in order]])
    assert_same_bits(theirs, ours, "five FMUs and a second plant in one process")


def pythons() -> dict[str, str | None]:
    """pyenv's (or the PATH's) CPython 3.9-3.13 executables, by version."""
    root = os.environ.get("PYENV_ROOT") or str(Path.home() / ".pyenv")
    out = {}
    for version in ("3.9", "3.10", "3.11", "3.12", "3.13"):
        found = sorted(glob.glob(f"{root}/versions/{version}.*/bin/python{version}"))
        out[version] = (found or [shutil.which(f"python{version}")])[-1]
    return out


@pytest.mark.parametrize("version", ["3.10", "3.11", "3.12", "3.13"])
def test_a_python_host_without_numpy_of_every_version(unzipped, reference, version):
    """All five FMUs in one stdlib-only Python host (``-I -S``: no site-packages) of each version:
    the FMUs run in that interpreter, import nothing beyond the standard library, and give fmpy's
    bits.  (Python 3.12's compensated ``sum()`` once made the differentiator differ by 3.6e-11.)"""
    exe = pythons()[version]
    if exe is None:
        pytest.skip(f"no CPython {version} on this machine (pyenv or PATH)")
    order = sorted(SPECS)
    args = [a for name in order for a in host_args(*unzipped[name], STOP)]
    proc = stdlib_host(exe, args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    imported = proc.stderr.rsplit("imported: ", 1)[-1].split()
    assert "numpy" not in imported and "pythonfmu" not in imported  # each FMU names its pythonfmu for its build
    assert any(m.startswith("pythonfmu_") for m in imported)
    ours = np.column_stack([reference[order[0]][:, :1], *[reference[n][:, 1:] for n in order]])
    assert_same_bits(parse(proc.stdout, hexed=True), ours, f"Python {version}")


def test_an_older_python_host_runs_all_five_in_the_interpreter_they_carry(unzipped, reference):
    """Python 3.9 cannot run the FMUs' code: each FMU's loader starts the interpreter it carries in
    a link namespace of its own, the first one started serves all five, and they give fmpy's bits
    (a light FMU, which carries none, is refused with the reason: tests/test_other_pythons.py)."""
    exe = pythons()["3.9"]
    if exe is None:
        pytest.skip("no CPython 3.9 on this machine (pyenv or PATH)")
    order = sorted(SPECS)
    args = [a for name in order for a in host_args(*unzipped[name], STOP)]
    proc = stdlib_host(exe, args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ours = np.column_stack([reference[order[0]][:, :1], *[reference[n][:, 1:] for n in order]])
    assert_same_bits(parse(proc.stdout, hexed=True), ours, "Python 3.9")


# -- start-up failures of the carried interpreter: NULL with the cause, never a dead host --------------


def broken_copy(unzipped, tmp_path, damage) -> tuple[Path, object]:
    fmu_dir, md = unzipped["FtqPlant"]
    copy = tmp_path / "FtqPlant"
    shutil.copytree(fmu_dir, copy)
    damage(copy / "resources" / "python")
    return copy, md


def _truncate_library(home: Path) -> None:
    lib = next((home / "lib").glob("libpython*.so*"))
    lib.write_bytes(lib.read_bytes()[:4096])


def _remove_encodings(home: Path) -> None:
    shutil.rmtree(next((home / "lib").glob("python3.*")) / "encodings")


def _remove_the_interpreter(home: Path) -> None:
    shutil.rmtree(home)


def _remove_a_module(home: Path) -> None:
    (next((home / "lib").glob("python3.*")) / "dataclasses.pyc").unlink()


@pytest.mark.parametrize(
    "damage, says",
    [
        (_truncate_library, "cannot load the Python interpreter it carries"),
        (_remove_encodings, "the Python interpreter it carries did not start"),
        (_remove_a_module, "No module named 'dataclasses'"),
        (_remove_the_interpreter, "needs the CPython shared library it was built with"),  # and none exists
    ],
    ids=["library", "encodings", "module", "no-interpreter"],
)
def test_a_broken_carried_interpreter_returns_null_and_says_why(unzipped, c_host, tmp_path, damage, says):
    copy, md = broken_copy(unzipped, tmp_path, damage)
    proc = without_python([str(c_host), *host_args(copy, md, 0.01)])
    assert proc.returncode == 4, proc.stderr  # fmi2Instantiate returned NULL; the host lives on
    assert says in proc.stderr
    assert "Fatal Python error" not in proc.stderr


def test_the_host_environment_does_not_steer_the_carried_interpreter(unzipped, reference, c_host, tmp_path):
    """PYTHONHOME, PYTHONPATH and PYTHONSTARTUP pointing at junk, a Latin-1 locale: the same bits."""
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "encodings.py").write_text("raise SystemExit('the host path was used')\n")
    env = {
        **BARE_ENV,
        "PYTHONHOME": str(junk),
        "PYTHONPATH": str(junk),
        "PYTHONSTARTUP": str(junk / "encodings.py"),
        "LANG": "de_DE.ISO-8859-1",
        "LC_ALL": "C",
    }
    fmu_dir, md = unzipped["FtqPlant"]
    proc = without_python([str(c_host), *host_args(fmu_dir, md, STOP)], env=env)
    assert proc.returncode == 0, proc.stderr
    assert_same_bits(parse(proc.stdout), reference["FtqPlant"], "FtqPlant with a hostile environment")


def test_self_contained_fmus_say_so_and_stay_small(fmus):
    """needsExecutionTool="false" (PyFMI refuses "true"), the carried interpreter inside, and each FMU
    within the 8 MB target."""
    for name, path in fmus.items():
        md = read_model_description(str(path))
        assert md.coSimulation.needsExecutionTool is False, name
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
        assert any(n.startswith("resources/python/lib/libpython3") for n in names), name
        assert f"resources/python/lib/python{sys.version_info.major}.{sys.version_info.minor}/os.pyc" in names
        assert path.stat().st_size <= 8 * 2**20, f"{name}: {path.stat().st_size} bytes"


def test_the_fmus_code_needs_no_package_but_the_standard_library():
    """The cores the FMUs carry import nothing outside the standard library (the probe of the build
    proves it for the slaves' whole life; this reads the sources)."""
    from ftq_fmu.fmu.build import vendored_files

    for rel, src in vendored_files().items():
        text = src.read_text()
        for bad in ("import numpy", "from numpy", "import scipy", "import fmpy"):
            assert bad not in text, f"{rel}: {bad}"
    code = "import sys, ftq_fmu.core.plant, ftq_fmu.core.controller; print('numpy' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.stdout.strip() == "False", proc.stderr


def test_a_state_serialized_in_one_process_resumes_in_another_with_no_python(unzipped, c_host, tmp_path):
    """The plant with noise in the C host on its carried interpreter: serialize the state at step 300
    into a file; a new process deserializes it and runs on: the same rows, bit for bit."""
    fmu_dir = tmp_path / "FtqPlant"
    shutil.copytree(unzipped["FtqPlant"][0], fmu_dir)
    md = unzipped["FtqPlant"][1]
    import json

    starts = fmu_dir / "resources" / "ftq_start_values.json"  # noise on: the generator's state must travel
    values = json.loads(starts.read_text())
    starts.write_text(json.dumps({**values, "noise_amplitude": 0.01, "noise_seed": 5}))
    state = tmp_path / "plant.state"
    whole = without_python(
        [str(c_host), *host_args(fmu_dir, md, STOP)], env={**BARE_ENV, "FMI2_HOST_SAVE": f"300:{state}"}
    )
    assert whole.returncode == 0, whole.stderr
    resumed = without_python(
        [str(c_host), *host_args(fmu_dir, md, STOP)], env={**BARE_ENV, "FMI2_HOST_RESUME": f"300:{state}"}
    )
    assert resumed.returncode == 0, resumed.stderr
    a, b = parse(whole.stdout), parse(resumed.stdout)
    assert np.ptp(a[:, 1] - a[0, 1]) > 0  # the noise is on
    assert_same_bits(b, a[300:], "resumed from the serialized state")
