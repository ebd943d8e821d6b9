"""Instances freed before initialisation, beside another FMU of the same exporter in the process.

pythonfmu's destructor crashes (``PySlaveInstance::clearLogBuffer``) on log messages still queued,
as every instance freed before initialisation has them; the loaders pass them on first.  In fmpy,
FMI 2.0 and 3.0: the plant stays instantiated while the differentiator is instantiated and freed
five times, then both are gone and the process exits 0 (ab4d115: SIGSEGV)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from builds import built

CHILD = r"""
import sys, tempfile
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

fmi, plant, differentiator = int(sys.argv[1]), sys.argv[2], sys.argv[3]
dirs = {}

def make(path):
    md = read_model_description(path)
    if path not in dirs:
        dirs[path] = extract(path, tempfile.mkdtemp(prefix="ftq_lifecycle_"))
    cls = FMU3Slave if fmi == 3 else FMU2Slave
    f = cls(guid=md.guid, unzipDirectory=dirs[path], modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=md.coSimulation.modelIdentifier)
    f.instantiate()
    return f

kept = make(plant)
for _ in range(5):
    make(differentiator).freeInstance()
kept.freeInstance()
print("freed")
"""


@pytest.mark.parametrize("fmi", [2, 3])
def test_instances_freed_before_initialisation(fmi, build_kind):
    fmus = {p.stem: p for p in built(build_kind, fmi)}
    cmd = [sys.executable, "-c", CHILD, str(fmi), str(fmus["FtqPlant"]), str(fmus["FtqDifferentiator"])]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"exit {proc.returncode} (a negative code is the signal):\n{proc.stderr[-2000:]}"
    assert proc.stdout.strip().splitlines()[-1] == "freed"
