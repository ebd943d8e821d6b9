"""FMU state: fmi2GetFMUstate / SetFMUstate and Serialize / DeSerialize capture the whole slave.

For each FMU, driven alone through fmpy with inputs that make it move: run to t1, take the state,
run on (A); restore the state and run the same steps again (B); serialize the state, and in a new
process deserialize it into a fresh instance and run the same steps (C).  A, B and C must be equal
bit for bit.  With pythonfmu's default state (the registered variables only) B differed: the core
objects (plant state, noise generator, differentiator chains, dynamic extension) were not in it.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from fmu_driver import Driven

from ftq_fmu.fmu.build import SPECS, build

H, T1, N = 1e-3, 0.2, 300
HERE = Path(__file__).parent

# inputs as functions of time, so that every replay sees the same ones
INPUTS = {
    "FtqPlant": {"u1": lambda t: 21.0 + math.sin(7 * t), "u2": lambda t: 0.02 * math.cos(3 * t)},
    "FtqDifferentiator": {"X_meas": lambda t: math.sin(2 * t), "psi_meas": lambda t: 0.3 * t},
    "FtqController": {"X_hat": lambda t: 0.1 * math.sin(t), "Z_hat": lambda t: 0.05 * math.sin(3 * t)},
    "FtqPid": {"X": lambda t: 0.1 * math.sin(t), "Vx": lambda t: 0.1 * math.cos(t)},
    "FtqReference": {},
}
PARAMS = {"FtqPlant": {"noise_amplitude": 1e-3, "noise_seed": 3}, "FtqController": {"hold_until": 0.0}}


def outputs(d: Driven) -> list[str]:
    return [v.name for v in d.md.modelVariables if v.causality == "output" and v.type == "Real"]


def run(d: Driven, name: str, k0: int, n: int) -> list[list[float]]:
    """n steps from t = k0 h; the outputs after each, as float hex (exact)."""
    outs, rows = outputs(d), []
    for k in range(k0, k0 + n):
        t = k * H
        for var, f in INPUTS[name].items():
            d.set([var], [f(t)])
        d.step(t, H)
        rows.append([v.hex() for v in d.get(outs)])
    return rows


def started(fmu: Path, name: str) -> Driven:
    d = Driven(fmu, PARAMS.get(name))
    d.exit_init()
    return d


CHILD = """
import json, sys
sys.path.insert(0, sys.argv[1])
from test_fmu_state import started, run
fmu, name, state_file, k0, n = sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]), int(sys.argv[6])
d = started(fmu, name)
state = d.fmu.deSerializeFMUstate(open(state_file, "rb").read())
d.fmu.setFMUState(state)
print(json.dumps(run(d, name, k0, n)))
d.close()
"""


@pytest.fixture(scope="module")
def fmus():
    return {p.stem: p for p in build()}


@pytest.mark.parametrize("name", sorted(SPECS))
def test_restoring_a_state_replays_the_run_bit_for_bit(fmus, name, tmp_path):
    assert 'canGetAndSetFMUstate="true"' in _model_description(fmus[name])
    d = started(fmus[name], name)
    k1 = round(T1 / H)
    run(d, name, 0, k1)
    state = d.fmu.getFMUState()
    a = run(d, name, k1, N)
    d.fmu.setFMUState(state)
    b = run(d, name, k1, N)
    assert a == b  # the same instance, restored
    assert a[0] != a[-1]  # it moved: the comparison means something
    blob = d.fmu.serializeFMUState(state)
    d.fmu.freeFMUState(state)
    d.close()
    state_file = tmp_path / "state.bin"
    state_file.write_bytes(bytes(blob))
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(HERE), str(fmus[name]), name, str(state_file), str(k1), str(N)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == a  # a new process, from the bytes


def _model_description(fmu: Path) -> str:
    import zipfile

    with zipfile.ZipFile(fmu) as zf:
        return zf.read("modelDescription.xml").decode()
