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
    names = [v.name for v in md.modelVariables
             if v.causality == "output" and v.type in ("Real", "Float64") and not v.dimensions]
    res = simulate_fmu(path, stop_time=0.5, output_interval=1e-3, output=names)
    key = md.fmiVersion[0] + "/" + md.coSimulation.modelIdentifier
    out[key] = {n: [float(x).hex() for x in res[n][-3:]] for n in names}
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


_VENVS: dict[str, str] = {}


def fmpy_python(version: str, tmp_path_factory, why_skipped: str = "") -> str:
    """The python of a fresh venv of CPython ``version`` with fmpy and numpy from PyPI, made once
    for the tests of this module; the test is skipped, with the reason, where it cannot be made."""
    if version not in _VENVS:
        exe = interpreter(version)
        if exe is None:
            pytest.skip(f"no Python {version} on this machine (pyenv or PATH){why_skipped}")
        venv = tmp_path_factory.mktemp(f"py{version}") / "venv"
        subprocess.run([exe, "-m", "venv", str(venv)], check=True, capture_output=True)
        python = str(venv / "bin" / "python")
        pip = subprocess.run([python, "-m", "pip", "install", "-q", "fmpy", "numpy"], capture_output=True, text=True)
        if pip.returncode != 0:
            pytest.skip(f"cannot install fmpy and numpy for Python {version}: {pip.stderr.strip()[-300:]}")
        _VENVS[version] = python
    return _VENVS[version]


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
    python = fmpy_python(version, tmp_path_factory)
    work = tmp_path_factory.mktemp("work")
    theirs = outputs(python, fmus, work)
    ours = outputs(sys.executable, fmus, work)
    assert sorted(theirs) == sorted(ours) and len(ours) == len(fmus)  # every FMU built
    differ = {fmu: [n for n in ours[fmu] if ours[fmu][n] != theirs[fmu][n]] for fmu in ours}
    assert not any(differ.values()), f"Python {version} gives other bits: {differ}"


#: 20 instances at once in one process (4 of each FMU), each stepped 10 ms, then freed
MANY = """
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
made = []
for path in sys.argv[1:]:
    md = read_model_description(path)
    folder = extract(path)
    for k in range(4):
        cls = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
        fmu = cls(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=f"{md.coSimulation.modelIdentifier}{k}")
        fmu.instantiate()
        if md.fmiVersion.startswith("3"):
            fmu.enterInitializationMode(startTime=0.0)
        else:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        made.append(fmu)
for fmu in made:
    t = 0.0
    for _ in range(10):
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=1e-3)
        t += 1e-3
for fmu in made:
    fmu.terminate()
    fmu.freeInstance()
print(len(made))
"""


#: one FMU on several threads: two instantiating and stepping at once, then one instance made
#: here, stepped on two new threads one after the other and freed on a third; prints whether every
#: instance's outputs are the bits of the one stepped on the main thread alone
THREADS = """
import sys, threading
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
folder = extract(path)
vrs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
def make(k):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier="FtqPlant", instanceName=f"t{k}")
    fmu.instantiate(loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu
def step(fmu, first, n):
    for i in range(first, first + n):
        fmu.doStep(currentCommunicationPoint=i * 1e-3, communicationStepSize=1e-3)
def finish(fmu):
    out = [x.hex() for x in fmu.getReal(vrs)]
    fmu.terminate()
    fmu.fmi2FreeInstance(fmu.component)
    return out
alone = make(0)
step(alone, 0, 200)
truth = finish(alone)
got, start = {}, threading.Barrier(2)
def at_once(k):
    start.wait()
    fmu = make(k)
    step(fmu, 0, 200)
    got[k] = finish(fmu)
def run(target, *args):
    thread = threading.Thread(target=target, args=args)
    thread.start()
    thread.join()
both = [threading.Thread(target=at_once, args=(k,)) for k in (1, 2)]
[t.start() for t in both]
[t.join() for t in both]
moved = make(3)
run(step, moved, 0, 100)
run(step, moved, 100, 100)
run(lambda: got.__setitem__(3, finish(moved)))
print(len(got), all(v == truth for v in got.values()))
"""


@pytest.fixture(scope="module")
def fmus3(tmp_path_factory):
    return [str(p) for p in build(fmi=3, dest=tmp_path_factory.mktemp("fmi3"))]


@pytest.mark.parametrize("version", ["3.8", "3.9", "forced"])
def test_a_host_on_an_older_python_runs_every_fmu_in_the_interpreter_it_carries(
    fmus, fmus3, version, tmp_path_factory, monkeypatch
):
    """fmpy on CPython 3.8 or 3.9 (older than the FMUs' code needs): each FMU's loader sees the
    host's Python is too old and starts the interpreter the FMU carries in a link namespace of its
    own, which every later FMU of the process shares; every FMU, 2.0 and 3.0, gives this Python's
    outputs (to 1e-12: fmpy 0.3.21 there computes its communication points as it likes), 40
    instances live at once, 2000 instantiate/free cycles give the same outputs and grow the host by
    at most 1 MB after the first 100, and instances on other threads (at once, or passed from
    thread to thread) give the bits of one on the main thread.  ``forced``: the same path in this
    Python (``FTQ_FMU_HOST_PYTHON_TOO_OLD=1`` makes the loaders take it), for a machine that has no
    3.8 or 3.9."""
    if version == "forced":
        monkeypatch.setenv("FTQ_FMU_HOST_PYTHON_TOO_OLD", "1")
        python = sys.executable
    else:
        python = fmpy_python(version, tmp_path_factory, "; the 'forced' case takes its path")
    work = tmp_path_factory.mktemp("work")
    every = [*fmus, *fmus3]
    theirs = outputs(python, every, work)
    monkeypatch.delenv("FTQ_FMU_HOST_PYTHON_TOO_OLD", raising=False)
    ours = outputs(sys.executable, every, work)
    if version == "forced":
        monkeypatch.setenv("FTQ_FMU_HOST_PYTHON_TOO_OLD", "1")
    assert sorted(theirs) == sorted(ours) and len(ours) == len(every)
    for fmu, values in ours.items():
        for name, hexes in values.items():
            a = [float.fromhex(x) for x in hexes]
            b = [float.fromhex(x) for x in theirs[fmu][name]]
            assert b == pytest.approx(a, rel=1e-12, abs=1e-12), (version, fmu, name)
    proc = subprocess.run([python, "-c", MANY, *every], capture_output=True, text=True, cwd=work, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split()[-1] == str(4 * len(every))
    # 2000 instantiate/free cycles, fmpy loading and unloading the library each time: one
    # interpreter serves them all (a namespace per cycle would run out after about ten)
    from test_fmu_contents import cycles_in

    for fmu in [f for f in every if f.endswith("FtqPlant.fmu")]:
        growth, same = cycles_in(python, Path(fmu))
        assert same, fmu
        assert growth <= 1024, f"{fmu}: {growth} kB after the first 100 cycles"
    # threads: two at once, and one instance passed from thread to thread, each thread started by the
    # host's libc (the interpreter's libc, in its namespace, gets its character tables set there)
    plant = [f for f in fmus if f.endswith("FtqPlant.fmu")][0]
    proc = subprocess.run([python, "-c", THREADS, plant], capture_output=True, text=True, cwd=work, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split()[-2:] == ["3", "True"], proc.stdout[-2000:]


@pytest.fixture(scope="module")
def portable_fmus():
    """The portable build's FMUs (``build(portable=True)``), FMI 2.0 and 3.0, checked to be portable
    (without zig the build makes the everyday FMUs instead)."""
    from fmpy import read_model_description

    from ftq_fmu.fmu import portable

    assert portable.zig() is not None, "the [test] extra brings zig (ziglang)"
    paths = [str(p) for fmi in (2, 3) for p in build(portable=True, fmi=fmi)]
    assert all("glibc >= 2.17," in read_model_description(p).description for p in paths)
    return paths


@pytest.mark.parametrize("version", ["3.10", "3.12", "3.13", "3.8"])
def test_the_portable_fmus_give_the_everyday_bits_in_other_pythons(
    fmus, fmus3, portable_fmus, version, tmp_path_factory
):
    """The portable FMUs (FMI 2.0 and 3.0) in fmpy on CPython 3.10, 3.12 and 3.13 (in the host's
    interpreter) give the everyday FMUs' outputs in this Python bit for bit; on 3.8 each starts the
    CPython 3.11.2 it carries, built for glibc 2.17, and gives them to 1e-12 (fmpy 0.3.21 there
    computes its communication points as it likes, as for the everyday FMUs)."""
    python = fmpy_python(version, tmp_path_factory)
    work = tmp_path_factory.mktemp("work")
    theirs = outputs(python, portable_fmus, work)
    ours = outputs(sys.executable, [*fmus, *fmus3], work)
    assert sorted(theirs) == sorted(ours) and len(ours) == len(portable_fmus)
    for fmu, values in ours.items():
        for name, hexes in values.items():
            if version != "3.8":
                assert theirs[fmu][name] == hexes, (version, fmu, name)
                continue
            a = [float.fromhex(x) for x in hexes]
            b = [float.fromhex(x) for x in theirs[fmu][name]]
            assert b == pytest.approx(a, rel=1e-12, abs=1e-12), (version, fmu, name)


def test_an_interpreter_in_a_namespace_of_its_own_serves_every_thread_of_a_current_host(fmus, tmp_path, monkeypatch):
    """``FTQ_FMU_OWN_INTERPRETER=1`` in this Python: the FMU's interpreter in a link namespace of its
    own, called from threads the host started (with no ``ftq_fmu_enter`` around the calls), gives
    the bits of the main thread's instance (THREADS)."""
    monkeypatch.setenv("FTQ_FMU_OWN_INTERPRETER", "1")
    plant = [f for f in fmus if f.endswith("FtqPlant.fmu")][0]
    proc = subprocess.run(
        [sys.executable, "-c", THREADS, plant], capture_output=True, text=True, cwd=tmp_path, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "in link namespace" in proc.stdout + proc.stderr
    assert proc.stdout.split()[-2:] == ["3", "True"], proc.stdout[-2000:]


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_light_fmu_in_an_older_python_is_refused_with_the_reason_never_a_crash(fmi, tmp_path_factory):
    """A light FMU carries no interpreter: in a 3.9 host, instantiate gives NULL (fmpy raises) and
    the loader's message says why; pythonfmu3's constructor, which crashes on a failed import, is
    never reached."""
    python = fmpy_python("3.9", tmp_path_factory)
    [fmu] = build(["FtqPlant"], dest=tmp_path_factory.mktemp("light"), light=True, fmi=fmi)
    code = (
        "import sys\nfrom fmpy import simulate_fmu\n"
        "try:\n    simulate_fmu(sys.argv[1], stop_time=0.01, debug_logging=True)\n"
        "except Exception as exc:\n    print('refused:', exc)\n"
    )
    proc = subprocess.run([python, "-c", code, str(fmu)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])  # no signal: a Python exception
    assert "refused:" in proc.stdout
    assert "needs CPython >= 3.10; the host runs Python 3.9" in proc.stdout + proc.stderr
