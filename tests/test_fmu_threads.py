"""FMUs instantiated and stepped on threads of a Python host (fmpy), beside another exporter's FMU.

FMI allows distinct instances on distinct threads.  In a process that runs Python (fmpy), the five
FMUs instantiated at the same moment on five threads (a barrier right before instantiate), then
stepped at once, give the bits of a sequential run; and one of them instantiated at the same moment
as a plain pythonfmu FMU (``tests/fmus/ftq_types_slave.py``, another exporter's build with no loader
of ours) on two threads works, ten times over.  Each case runs in a child process: a crash fails
one test with its signal, never the test run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from builds import built

HERE = Path(__file__).parent

CHILD = r"""
import json, sys, tempfile, threading
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

paths, mode, steps = json.loads(sys.argv[1]), sys.argv[2], int(sys.argv[3])

def open_fmu(path, name):
    md = read_model_description(path)
    d = extract(path, tempfile.mkdtemp(prefix="ftq_threads_"))
    f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    return f, outs

def run(f, outs, rows, barrier=None):
    if barrier is not None:
        barrier.wait()
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    if barrier is not None:
        barrier.wait()
    for k in range(steps):
        f.doStep(k * 1e-3, 1e-3)
        rows.append([v.hex() for v in f.getReal(outs)] if outs else [])
    f.terminate()
    f.freeInstance()

opened = [open_fmu(p, f"i{i}") for i, p in enumerate(paths)]
rows = [[] for _ in opened]
if mode == "sequential":
    for (f, outs), r in zip(opened, rows):
        run(f, outs, r)
else:
    barrier = threading.Barrier(len(opened))
    threads = [threading.Thread(target=run, args=(f, outs, r, barrier)) for (f, outs), r in zip(opened, rows)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
print(json.dumps(rows))
"""


def _child(paths: list[Path], mode: str, steps: int = 100) -> list:
    cmd = [sys.executable, "-c", CHILD, json.dumps([str(p) for p in paths]), mode, str(steps)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"exit {proc.returncode} (a negative code is the signal):\n{proc.stderr[-3000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def fmus(build_kind):
    return built(build_kind)


def test_five_fmus_instantiated_and_stepped_at_once_on_five_threads(fmus):
    sequential = _child(fmus, "sequential")
    assert all(len(r) == 100 for r in sequential)
    for _ in range(3):
        assert _child(fmus, "threads") == sequential


def test_beside_another_exporters_pythonfmu_fmu_on_two_threads(fmus, types_fmu):
    plant = next(p for p in fmus if p.stem == "FtqPlant")
    sequential = _child([plant, types_fmu], "sequential", 20)
    for _ in range(10):
        assert _child([plant, types_fmu], "threads", 20) == sequential
