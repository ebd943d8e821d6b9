"""FMU state: fmi2GetFMUstate / SetFMUstate and Serialize / DeSerialize capture the whole slave.

For each FMU, driven alone through fmpy with inputs that make it move: run to t1, take the state,
run on (A); restore the state and run the same steps again (B); serialize the state, and in a new
process deserialize it into a fresh instance and run the same steps (C).  A, B and C must be equal
bit for bit, in the FMI 2.0 and the FMI 3.0 builds.  With pythonfmu's default state (the registered
variables only) B differed: the core objects (plant state, noise generator, differentiator chains,
dynamic extension) were not in it.

The state is data, never code (docs/FMU_STATE.md): each core's ``state()`` is plain data that its
``restore`` checks field by field; the serialized bytes are a frame (magic, version, GUID, JSON,
CRC-32) that deserializing parses with struct and json only.  Tested in-process (the cores, the
frame, the slaves through their Python adapters, no FMU build) and through fmpy (a pickle, a damaged
state and another FMU's state are refused and run nothing; the process survives).
"""

from __future__ import annotations

import json
import math
import os
import pickle
import random
import re
import shlex
import struct
import subprocess
import sys
import threading
import zlib
from pathlib import Path

import pytest
from builds import BUILD_KINDS, built
from fmu_driver import Driven, Driven3

from ftq_fmu.core.controller import FLController
from ftq_fmu.core.differentiator import ChainDifferentiator, FixedTimeDifferentiator, observer_gains_from_pole
from ftq_fmu.core.params import QuadrotorParams
from ftq_fmu.core.pid import PIDController
from ftq_fmu.core.plant import Plant
from ftq_fmu.core.snapshot import is_plain
from ftq_fmu.core.trajectory import paper_reference
from ftq_fmu.fmu.block import INTERFACE_FILE, InvalidState, crc32, decode_state, encode_state
from ftq_fmu.fmu.build import SPECS
from ftq_fmu.fmu.slaves.ftq_controller_slave import FtqController
from ftq_fmu.fmu.slaves.ftq_differentiator_slave import FtqDifferentiator
from ftq_fmu.fmu.slaves.ftq_pid_slave import FtqPid
from ftq_fmu.fmu.slaves.ftq_plant_slave import FtqPlant
from ftq_fmu.fmu.slaves.ftq_reference_slave import FtqReference

H, T1, N = 1e-3, 0.2, 300
HERE = Path(__file__).parent

# inputs as functions of time, so that every replay sees the same ones
INPUTS = {
    "FtqPlant": {"u1": lambda t: 21.0 + math.sin(7 * t), "u2": lambda t: 0.02 * math.cos(3 * t)},
    "FtqDifferentiator": {"X_meas": lambda t: math.sin(2 * t), "psi_meas": lambda t: 0.3 * t},
    "FtqController": {"X_hat": lambda t: 0.1 * math.sin(t), "Z_hat": lambda t: 0.05 * math.sin(3 * t)},
    "FtqPid": {"X": lambda t: 0.1 * math.sin(t), "Vx": lambda t: 0.1 * math.cos(t)},
    "FtqReference": {},
    "FtqDisturbance": {},  # no inputs: its outputs are functions of time (PARAMS makes them move)
}
PARAMS = {
    "FtqPlant": {"noise_amplitude": 1e-3, "noise_seed": 3},
    "FtqController": {"hold_until": 0.0},
    "FtqDisturbance": {"amplitude_Fx": 0.5, "frequency_Fx": 2.0, "bias_Mr": 0.1, "t_on": 0.0},
}


def outputs(d: Driven) -> list[str]:
    """The Real (FMI 3.0: Float64) outputs."""
    return [v.name for v in d.md.modelVariables if v.causality == "output" and v.type in ("Real", "Float64")]


def run(d: Driven, name: str, k0: int, n: int) -> list[list[float]]:
    """n steps from t = k0 h; the outputs after each, as float hex (exact); FMI 2.0 or 3.0."""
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
def fmus(build_kind):
    return {p.stem: p for p in built(build_kind)}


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


# -- the FMI 3.0 builds: the same replay through fmpy's FMU3Slave ------------------------------------
def started3(fmu: Path, name: str) -> Driven3:
    d = Driven3(fmu, PARAMS.get(name))
    d.exit_init()
    return d


CHILD3 = """
import json, sys
sys.path.insert(0, sys.argv[1])
from test_fmu_state import started3, run
fmu, name, state_file, k0, n = sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]), int(sys.argv[6])
d = started3(fmu, name)
state = d.fmu.deserializeFMUState(open(state_file, "rb").read())
d.fmu.setFMUState(state)
print(json.dumps(run(d, name, k0, n)))
d.close()
"""


@pytest.fixture(scope="module")
def fmus3(build_kind):
    return {p.stem: p for p in built(build_kind, fmi=3)}


@pytest.mark.parametrize("name", sorted(SPECS))
def test_an_fmi3_state_replays_the_run_bit_for_bit(fmus3, name, tmp_path):
    """slave_base3.py shares Block's state: the FMI 3.0 builds replay as the FMI 2.0 ones do."""
    assert 'canGetAndSetFMUState="true"' in _model_description(fmus3[name])
    d = started3(fmus3[name], name)
    k1 = round(T1 / H)
    run(d, name, 0, k1)
    state = d.fmu.getFMUState()
    a = run(d, name, k1, N)
    d.fmu.setFMUState(state)
    assert run(d, name, k1, N) == a
    assert a[0] != a[-1]
    blob = bytes(d.fmu.serializeFMUState(state))
    assert blob[:8] == b"FTQSTATE" and blob[-4:] == zlib.crc32(blob[:-4]).to_bytes(4, "little")
    d.fmu.freeFMUState(state)
    d.close()
    state_file = tmp_path / "state.bin"
    state_file.write_bytes(blob)
    proc = subprocess.run(
        [sys.executable, "-c", CHILD3, str(HERE), str(fmus3[name]), name, str(state_file), str(k1), str(N)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == a


# -- two builds of one FMU in one process ------------------------------------------------------------
CHILD_TWO_BUILDS = """
import json, sys
sys.path.insert(0, sys.argv[1])
from test_fmu_state import started, run
found = []
drivers = [started(path, "FtqPlant") for path in sys.argv[2:]]
for d in drivers:
    rows = run(d, "FtqPlant", 0, 5)
    state = d.fmu.getFMUState()
    found.append({"guid": d.md.guid, "state": bytes(d.fmu.serializeFMUstate(state)).hex(), "rows": rows})
    d.fmu.freeFMUState(state)
refused = []
for d, other in zip(drivers, reversed(found)):  # each build refuses the other's state
    try:
        d.fmu.deSerializeFMUstate(bytes.fromhex(other["state"]))
        refused.append(False)
    except Exception:
        refused.append(True)
for d in drivers:
    d.close()
modules = sorted(m for m in sys.modules if m.startswith("ftq_plant_slave"))
print(json.dumps({"found": found, "refused": refused, "modules": modules}))
"""


def test_two_builds_of_one_fmu_in_one_process_keep_their_own_code_and_states(tmp_path):
    """The everyday and the portable FtqPlant in one fmpy process: each runs its own modules (a
    host's Python imports a module name once, so shared names would run the first build's code for
    both), each state names its own FMU, so a state serialized there resumes in a fresh process of
    its build, and each refuses the other's."""
    paths = [built(kind)[0].with_name("FtqPlant.fmu") for kind in BUILD_KINDS]
    proc = subprocess.run(
        [sys.executable, "-c", CHILD_TWO_BUILDS, str(HERE), *map(str, paths)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    guids = [f["guid"] for f in got["found"]]
    assert len(set(guids)) == 2 and len(got["modules"]) == 4, got["modules"]  # two scripts, two _impl
    for f in got["found"]:
        assert f["guid"].encode() in bytes.fromhex(f["state"])[:64]
    assert got["found"][0]["rows"] == got["found"][1]["rows"]  # the same model
    assert got["refused"] == [True, True]
    state_file = tmp_path / "state.bin"
    state_file.write_bytes(bytes.fromhex(got["found"][1]["state"]))  # the portable one's, in a fresh process
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(HERE), str(paths[1]), "FtqPlant", str(state_file), "5", "3"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]


# -- bytes that are not a state of the FMU, through fmpy: refused, nothing run, the process lives ---
CHILD_REFUSE = """
import json, sys
sys.path.insert(0, sys.argv[1])
import test_fmu_state as t
fmi, fmu, name, blob_file, k1 = int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5], int(sys.argv[6])
started, run = (t.started3, t.run) if fmi == 3 else (t.started, t.run)
d = started(fmu, name)
d.fmu.setDebugLogging(True, [])  # the slave's messages on stdout (fmpy's logger)
run(d, name, 0, k1)
blob = open(blob_file, "rb").read()
outcome = "accepted"
try:
    state = d.fmu.deserializeFMUState(blob) if fmi == 3 else d.fmu.deSerializeFMUstate(blob)
    d.fmu.setFMUState(state)
except Exception as exc:  # fmpy raises on an error status
    outcome = "refused: " + str(exc)
after = run(d, name, k1, 20)  # the instance is as it was before the call
d.close()
d = started(fmu, name)
plain = run(d, name, 0, k1 + 20)[k1:]
d.close()
print(json.dumps({"outcome": outcome, "unchanged": after == plain}), flush=True)
if sys.argv[7] == "pythonfmu":  # the exporter's bare binary: its exit-time use-after-free (sspmaster/quirks.py)
    import os  # aborts the process now and then after the work is done; the loader carries the fix

    os._exit(0)
"""


class _Exploit:
    """Pickled, it would run a shell command on unpickling (``__reduce__``)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(str(self.marker))}",))


def _refusals(fmus: dict, serialize, tmp_path: Path) -> dict[str, bytes]:
    """Bytes the PID FMU must refuse: a pickle that runs a command, a flipped payload byte, another
    FMU's state, garbage; and frames the C loader passes (this FMU's GUID, a right checksum) with a
    payload that is no state, or a state a field of which does not fit."""
    from fmpy import read_model_description

    guid = read_model_description(str(fmus["FtqPid"])).guid
    good = serialize(fmus["FtqPid"], "FtqPid")
    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0x01
    state = decode_state(good, guid)
    assert not isinstance(state, InvalidState), state
    state["cores"]["ctrl"]["integral"].pop()
    return {
        "pickle": pickle.dumps(_Exploit(tmp_path / "pwned"), protocol=4),
        "flipped": bytes(flipped),
        "other_fmu": serialize(fmus["FtqPlant"], "FtqPlant"),  # offered to the PID
        "garbage": random.Random(3).randbytes(64),
        "no_state": encode_state([], guid),
        "bad_field": encode_state(state, guid),
    }


def _without_loader(fmu: Path, dest: Path) -> Path:
    """A copy of ``fmu`` whose binary is pythonfmu's own (``<model>.pythonfmu.so`` as ``<model>.so``):
    the bytes go straight to the Python layer, as in an FMU without the native loader's checks."""
    import zipfile

    out = dest / fmu.name
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        names = src.namelist()
        for name in names:
            data = src.read(name)
            if name.startswith("binaries/") and name.endswith(f"/{fmu.stem}.so"):
                data = src.read(name[: -len(".so")] + ".pythonfmu.so")
            dst.writestr(name, data)
    return out


def _serialize2(fmu: Path, name: str) -> bytes:
    d = started(fmu, name)
    run(d, name, 0, 5)
    state = d.fmu.getFMUState()
    blob = bytes(d.fmu.serializeFMUstate(state))
    d.fmu.freeFMUState(state)
    d.close()
    return blob


def _serialize3(fmu: Path, name: str) -> bytes:
    d = started3(fmu, name)
    run(d, name, 0, 5)
    state = d.fmu.getFMUState()
    blob = bytes(d.fmu.serializeFMUState(state))
    d.fmu.freeFMUState(state)
    d.close()
    return blob


@pytest.mark.parametrize("loader", ["native", "pythonfmu"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_an_fmu_refuses_bytes_that_are_not_its_state_and_runs_nothing(fmus, fmus3, fmi, loader, tmp_path):
    """Bytes that are not a state of the PID FMU (``_refusals``), deserialized and set through fmpy:
    nothing runs (the pickle's file is not created), the process survives, and the instance steps on
    as if the calls had not been made.  Through the native loader, which checks the frame itself and
    answers fmi2Error, and through pythonfmu's binary alone, where the Python layer refuses: its
    deserialize gives a refused state, and setting it logs the reason."""
    group, serialize = (fmus3, _serialize3) if fmi == 3 else (fmus, _serialize2)
    pid = group["FtqPid"] if loader == "native" else _without_loader(group["FtqPid"], tmp_path)
    marker = tmp_path / "pwned"
    for what, blob in _refusals(group, serialize, tmp_path).items():
        blob_file = tmp_path / f"{what}.bin"
        blob_file.write_bytes(blob)
        proc = subprocess.run(
            [sys.executable, "-c", CHILD_REFUSE, str(HERE), str(fmi), str(pid), "FtqPid", str(blob_file), "10", loader],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert not marker.exists(), f"{what}: the pickle ran"
        assert proc.returncode == 0, f"{what}: {proc.stderr[-2000:]}"
        result = json.loads(proc.stdout.strip().splitlines()[-1])
        assert result["unchanged"], f"{what}: {result}"
        if loader == "pythonfmu" and what in ("pickle", "bad_field"):  # the slave's own refusal, logged
            assert "setting the FMU state failed, nothing changed" in proc.stdout, proc.stdout[-2000:]


# -- in-process: the cores' state() and restore() -----------------------------------------------------
def _plant():
    return Plant(QuadrotorParams(), [0.1 * i for i in range(12)], 2, 1e-3, 5)


def _drive_plant(p: Plant, k: int) -> None:
    t = k * H
    p.step([21.0 + math.sin(7 * t), 0.02 * math.cos(3 * t), 0.01, -0.01], [0.0, 0.1, 0.0, 0.0, 0.0, 0.001], H)


def _chain(method: str, substeps: int):
    return lambda: ChainDifferentiator(observer_gains_from_pole(4, 12.0), 0.02, None, method, substeps)


def _drive_chain(c: ChainDifferentiator, k: int) -> None:
    t = k * H
    c.step(math.sin(2 * t), 0.1 * math.cos(t), H)


def _drive_diff(d: FixedTimeDifferentiator, k: int) -> None:
    t = k * H
    d.step([math.sin(2 * t), 0.5 * t, -math.cos(t), 0.3 * t], [0.0, 0.1, 0.0, 0.0], H)


_REF = paper_reference()


def _controller():
    return FLController(hold_until=0.01, hold_for_convergence=True)


def _drive_controller(c: FLController, k: int) -> None:
    t = k * H
    z = [0.1 * math.sin(t), 0.1 * math.cos(t), -0.1 * math.sin(t), -0.1 * math.cos(t)] * 3 + [0.3 * t, 0.3]
    c.t_max = 0.02
    c.compute(t, z, _REF(t))
    c.advance(H)


def _drive_pid(c: PIDController, k: int) -> None:
    t = k * H
    x = [0.1 * math.sin(t), 0.0, 0.05 * t, 0.01, 0.0, 0.0, 0.1 * math.cos(t), 0.0, 0.05, 0.0, 0.0, 0.0]
    c.compute(t, x, _REF(t))
    c.advance(H)


CORES = {
    "plant": (_plant, _drive_plant),
    "chain_implicit_euler_1": (_chain("implicit_euler", 1), _drive_chain),  # the root's warm start
    "chain_implicit_euler_3": (_chain("implicit_euler", 3), _drive_chain),
    "chain_rk4_2": (_chain("rk4", 2), _drive_chain),
    "differentiator": (lambda: FixedTimeDifferentiator(method="implicit_euler"), _drive_diff),
    "controller": (_controller, _drive_controller),
    "pid": (PIDController, _drive_pid),
}


def _dump(state) -> str:
    return json.dumps(state, sort_keys=True)  # floats by repr: equal strings are equal bits


@pytest.mark.parametrize("name", sorted(CORES))
def test_a_core_restored_from_its_plain_state_replays_bit_for_bit(name):
    """Run 50 steps, take state(), run 50 more (A); a fresh core restored from the state's JSON runs
    the same 50 (B): the states after every step are equal, bit for bit (for the implicit chains:
    the sub-step's powers, computed afresh after restore, give the same bits)."""
    make, drive = CORES[name]
    core = make()
    for k in range(50):
        drive(core, k)
    state = core.state()
    assert is_plain(state) and type(state) is dict
    frozen = _dump(state)
    a = []
    for k in range(50, 100):
        drive(core, k)
        a.append(_dump(core.state()))
    assert _dump(state) == frozen  # later steps do not change a state taken
    assert a[0] != a[-1]
    fresh = make()
    fresh.restore(json.loads(frozen))
    b = []
    for k in range(50, 100):
        drive(fresh, k)
        b.append(_dump(fresh.state()))
    assert a == b


def test_the_chains_state_holds_every_field_that_evolves():
    c = _chain("implicit_euler", 1)()
    before = dict(vars(c))
    for k in range(20):
        _drive_chain(c, k)
    changed = {k for k, v in vars(c).items() if before.get(k, object()) != v}
    derived = {"_dt", "_dtp", "_dtm", "_half_gains", "_coeffs", "_den", "_r1", "_rcoef", "_sums", "_backwards"}
    assert changed - derived == set(ChainDifferentiator.STATE_FIELDS)
    assert c.state()["y_prev"] is not None and _chain("rk4", 1)().state()["y_prev"] is None


def _set(path: str, value):
    """A mutation of a state: the entry at ``path`` ("x.3", "_rng.state", "channels.1.z") set to ``value``."""

    def mutate(state):
        *head, last = path.split(".")
        node = state
        for key in head:
            node = node[int(key)] if isinstance(node, list) else node[key]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value

    return mutate


def _drop(key: str):
    return lambda state: state.pop(key)


def _shorten(path: str):
    def mutate(state):
        node = state
        for key in path.split("."):
            node = node[int(key)] if isinstance(node, list) else node[key]
        node.pop()

    return mutate


REJECTED = [
    ("plant", _drop("y"), r"missing \['y'\]"),
    ("plant", _set("extra", 1.0), r"unknown \['extra'\]"),
    ("plant", _shorten("x"), r"'Plant\.x': expected 12 entries, got 11"),
    ("plant", _set("x.3", "1.0"), r"'Plant\.x\[3\]': expected float, got str"),
    ("plant", _set("x.3", 1), r"'Plant\.x\[3\]': expected float, got int"),
    ("plant", _set("y", None), r"'Plant\.y': expected a list, got None"),
    ("plant", _set("_rng.state", 1.5), r"'Plant\._rng\.state': expected int, got float"),
    ("plant", _set("_rng.state", True), r"'Plant\._rng\.state': expected int, got bool"),
    ("plant", _set("_rng.state", -1), r"'UniformNoise\.state'"),
    ("plant", _set("_rng.increment", 2), r"'UniformNoise\.increment'"),
    ("plant", _drop("_rng"), r"missing \['_rng'\]"),
    ("chain_implicit_euler_1", _set("y_prev", "0.5"), r"'ChainDifferentiator\.y_prev': expected a float or None"),
    ("chain_implicit_euler_1", _set("_ell", None), r"'ChainDifferentiator\._ell': expected float, got None"),
    ("chain_implicit_euler_1", _shorten("z"), r"'ChainDifferentiator\.z': expected 4 entries, got 3"),
    ("differentiator", _shorten("channels"), r"'FixedTimeDifferentiator\.channels': expected 4 entries, got 3"),
    ("differentiator", _shorten("channels.3.z"), r"'FixedTimeDifferentiator\.channels\[3\]\.z': expected 2 entries"),
    ("differentiator", _set("channels.1._ell_prev", [0.0]), r"channels\[1\]\._ell_prev': expected a float or None"),
    ("differentiator", _set("channels", {}), r"'FixedTimeDifferentiator\.channels': expected a list, got dict"),
    ("controller", _set("holding", 1), r"'FLController\.holding': expected bool, got int"),
    ("controller", _set("zeta", True), r"'FLController\.zeta': expected float, got bool"),
    ("controller", _shorten("recon"), r"'FLController\.recon': expected 5 entries, got 4"),
    ("controller", _drop("t_max"), r"missing \['t_max'\]"),
    ("pid", _set("_err.0", None), r"'PIDController\._err\[0\]': expected float, got None"),
    ("pid", _shorten("attitude_cmd"), r"'PIDController\.attitude_cmd': expected 2 entries, got 1"),
]


@pytest.mark.parametrize(("name", "mutate", "match"), REJECTED, ids=[f"{n}-{m}" for n, _, m in REJECTED])
def test_restore_rejects_a_state_that_is_not_the_cores_naming_the_field(name, mutate, match):
    make, drive = CORES[name]
    core = make()
    for k in range(10):
        drive(core, k)
    state = json.loads(_dump(core.state()))
    mutate(state)
    victim = make()
    for k in range(3):
        drive(victim, k)
    before = _dump(victim.state())
    with pytest.raises(ValueError, match=match):
        victim.restore(state)
    assert _dump(victim.state()) == before  # nothing changed


def test_restore_rejects_what_is_not_a_dict():
    for core in (_plant(), PIDController(), FixedTimeDifferentiator()):
        with pytest.raises(ValueError, match="a state is a dict"):
            core.restore([1.0, 2.0])


def test_an_optional_field_takes_a_float_or_none():
    c = _chain("rk4", 1)()
    state = c.state()
    c.restore({**state, "y_prev": 0.25, "_ell_prev": None})
    assert c.y_prev == 0.25 and c._ell_prev is None and c._dt is None


# -- in-process: the frame --------------------------------------------------------------------------
GUID = "{5e1f0000-test-4000-8000-000000000001}"


class _GuidPlant(FtqPlant):
    """The plant slave with a known GUID (the class attribute: ``_layout`` reads none then)."""

    _guid = GUID


def _slave(cls=_GuidPlant, steps: int = 20, resources=None):
    s = cls(instance_name="s", resources=resources)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.set_real([s._index["noise_amplitude"]], [1e-3])
    s.exit_initialization_mode()
    for k in range(steps):
        s._x[s._index["u1"]] = 21.0 + math.sin(7 * k * H)
        assert s.do_step(k * H, H)
    return s


def _frame_parts(blob: bytes):
    magic, version, g = struct.unpack_from("<8sII", blob)
    guid = blob[16 : 16 + g].decode()
    (p,) = struct.unpack_from("<Q", blob, 16 + g)
    payload = blob[24 + g : 24 + g + p]
    (crc,) = struct.unpack_from("<I", blob, 24 + g + p)
    return magic, version, guid, payload, crc, 24 + g + p


def _with_crc(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def _frame(payload: bytes, guid: str = GUID, version: int = 1) -> bytes:
    g = guid.encode()
    return _with_crc(b"FTQSTATE" + struct.pack("<II", version, len(g)) + g + struct.pack("<Q", len(payload)) + payload)


def test_the_crc_is_zlibs():
    rng = random.Random(11)
    for data in (b"", b"a", b"123456789", rng.randbytes(1000), rng.randbytes(70_001), bytes(range(256)) * 3):
        assert crc32(data) == zlib.crc32(data)
    assert crc32(b"123456789") == 0xCBF43926  # the standard check value
    assert crc32(b"6789", crc32(b"12345")) == zlib.crc32(b"123456789")  # as zlib's, it continues


def test_the_frame_is_the_documented_one():
    s = _slave()
    state = s._get_fmu_state()
    blob = _GuidPlant._fmu_state_to_bytes(state)  # on the class, as pythonfmu calls it
    magic, version, guid, payload, crc, end = _frame_parts(blob)
    assert (magic, version, guid, end + 4) == (b"FTQSTATE", 1, GUID, len(blob))
    assert crc == zlib.crc32(blob[:end])
    assert payload == json.dumps(state, sort_keys=True, separators=(",", ":")).encode()
    assert json.loads(payload) == state and set(state) == {"block", "attributes", "cores", "rebuilt"}
    assert set(state["cores"]) == {"plant"} and set(state["cores"]["plant"]) == {"x", "y", "_rng"}
    assert _GuidPlant._fmu_state_from_bytes(blob) == state
    assert _frame(payload) == blob
    assert encode_state(state, GUID) == blob and decode_state(blob, GUID) == state


def _reason(data) -> str:
    got = _GuidPlant._fmu_state_from_bytes(data)
    assert isinstance(got, InvalidState), got
    assert _GuidPlant._fmu_state_to_bytes(got) == b""  # what a loader reads as "invalid"
    return got.reason


def test_a_damaged_frame_is_refused_with_its_reason():
    blob = _GuidPlant._fmu_state_to_bytes(_slave()._get_fmu_state())
    *_, end = _frame_parts(blob)
    payload_byte = bytearray(blob)
    payload_byte[end - 10] ^= 0x20
    assert _reason(bytes(payload_byte)) == "FMU state: checksum mismatch"
    crc_byte = bytearray(blob)
    crc_byte[-1] ^= 0x01
    assert _reason(bytes(crc_byte)) == "FMU state: checksum mismatch"
    for n in (0, 5, 8, 20, 30, end - 1, len(blob) - 1):
        assert _reason(blob[:n]).startswith("FMU state: truncated"), n
    assert "after the end of the frame" in _reason(blob + b"\0")
    assert "not an ftq-fmu FMU state" in _reason(b"NOTSTATE" + blob[8:])
    garbage = random.Random(5).randbytes(64)
    assert garbage[0] != 0x80
    assert _reason(garbage) == "FMU state: not an ftq-fmu FMU state (no FTQSTATE header)"


def test_every_single_bit_flip_is_refused_and_nothing_raises():
    blob = _GuidPlant._fmu_state_to_bytes(_slave(steps=2)._get_fmu_state())
    for i in range(len(blob)):
        for bit in (0x01, 0x80):
            damaged = bytearray(blob)
            damaged[i] ^= bit
            assert isinstance(_GuidPlant._fmu_state_from_bytes(bytes(damaged)), InvalidState), i


def test_a_state_of_another_fmu_is_refused():
    state = _slave()._get_fmu_state()
    other = encode_state(state, "{another-guid}")
    assert _reason(other) == f"FMU state written by another FMU (GUID '{{another-guid}}'; this FMU's is '{GUID}')"
    assert "another FMU" in _reason(encode_state(state, ""))


def test_a_frame_of_another_version_or_with_a_payload_that_is_no_state_is_refused():
    payload = json.dumps(_slave()._get_fmu_state(), sort_keys=True).encode()
    assert _reason(_frame(payload, version=2)) == "FMU state: format version 2; this FMU reads version 1"
    assert _reason(_frame(b"{not json")).startswith("FMU state: the payload is not JSON")
    assert _reason(_frame(b"\xff\xfe")).startswith("FMU state: the payload is not JSON")
    assert _reason(_frame(b"[" * 100_000)).startswith("FMU state: the payload is not JSON")
    for wrong in ([], {"block": {}}, {"block": {}, "attributes": {}, "cores": {}, "rebuilt": []}):
        assert _reason(_frame(json.dumps(wrong).encode())).startswith("FMU state: not a state of an ftq-fmu FMU")
    state = json.loads(payload)
    state["cores"]["plant"] = [1.0]
    assert "'cores' must be a dict of plain dicts" in _reason(_frame(json.dumps(state).encode()))


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_a_pickle_is_refused_and_never_run(protocol, tmp_path):
    marker = tmp_path / "pwned"
    blob = pickle.dumps(_Exploit(marker), protocol=protocol)
    reason = _reason(blob)
    if blob[:1] == b"\x80":  # protocols 2 and later: the header of earlier ftq-fmu FMUs' states
        assert reason == "FMU state: an FMU state in the old pickle format of earlier ftq-fmu FMUs: refused"
    else:
        assert "not an ftq-fmu FMU state" in reason
    s = _slave()
    s._set_fmu_state(_GuidPlant._fmu_state_from_bytes(blob))
    assert not marker.exists()


def test_from_bytes_never_raises():
    s = _slave()
    state = s._get_fmu_state()
    before = _dump(state)
    state["cores"]["plant"]["x"] = "deep"
    for depth in (900, 5000):  # nested lists: parsed, or refused; set, they are refused with a logged error
        deep = json.dumps(state).replace('"deep"', "[" * depth + "]" * depth).encode()
        got = _GuidPlant._fmu_state_from_bytes(_frame(deep))
        s._set_fmu_state(got)
        assert _dump(s._get_fmu_state()) == before and len(_errors(s)) == 1 + (depth == 5000)
    for data in (None, 3, "FTQSTATE", bytearray(b"FTQSTATE"), memoryview(b"\x80\x04"), b"\x00" * 28):
        assert isinstance(_GuidPlant._fmu_state_from_bytes(data), InvalidState)
    for junk in (
        None,
        [],
        {"block": 1},
        InvalidState("x"),
        {"block": {}, "attributes": {}, "cores": {}, "rebuilt": []},
    ):
        assert _GuidPlant._fmu_state_to_bytes(junk) == b""


# -- in-process: the slaves' state through their Python adapters (FMI 2.0 and 3.0) --------------------
SLAVES = {c.__name__: c for c in (FtqPlant, FtqDifferentiator, FtqController, FtqPid, FtqReference)}


def _fmi3_class(cls):
    """The slave script over the FMI 3.0 adapter, as the FMI 3.0 build carries it (``slave_base3.py``
    under the name ``slave_base``)."""
    source = Path(sys.modules[cls.__module__].__file__).read_text()
    source = source.replace("from ftq_fmu.fmu.slave_base import", "from ftq_fmu.fmu.slave_base3 import")
    namespace = {"__name__": f"fmi3_{cls.__module__.rsplit('.', 1)[-1]}"}
    exec(compile(source, f"<{cls.__name__} over slave_base3>", "exec"), namespace)  # noqa: S102 - our own script
    return namespace[cls.__name__]


SLAVE_INPUTS = {**INPUTS, "FtqController": {"X_hat": INPUTS["FtqController"]["X_hat"], "T_max": lambda t: 0.05}}


def _drive(s, name: str, k0: int, n: int) -> list[str]:
    rows = []
    for k in range(k0, k0 + n):
        t = k * H
        for var, f in SLAVE_INPUTS[name].items():
            s._x[s._index[var]] = f(t)
        assert s.do_step(t, H), s._failed
        rows.append(repr(s._x))
    return rows


def _started_slave(cls, name: str):
    s = cls(instance_name="s", resources=None)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    for var, value in PARAMS.get(name, {}).items():
        s._x[s._index[var]] = value
    s.exit_initialization_mode()
    return s


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", sorted(SLAVES))
def test_a_slave_replays_from_its_state_and_from_its_bytes(name, fmi):
    cls = SLAVES[name] if fmi == 2 else _fmi3_class(SLAVES[name])
    s = _started_slave(cls, name)
    _drive(s, name, 0, 30)
    state = s._get_fmu_state()
    assert is_plain(state)
    blob = cls._fmu_state_to_bytes(state)
    a = _drive(s, name, 30, 40)
    s._set_fmu_state(state)
    assert _drive(s, name, 30, 40) == a
    s._set_fmu_state(state)  # a state stays reusable
    assert _drive(s, name, 30, 40) == a
    fresh = _started_slave(cls, name)
    fresh._set_fmu_state(cls._fmu_state_from_bytes(blob))
    assert _drive(fresh, name, 30, 40) == a
    assert _errors(s) == _errors(fresh) == []


def _errors(s) -> list[str]:
    return [m.msg for m in s.log_queue if m.status.name.lower() == "error"]


def test_setting_a_refused_state_logs_the_reason_and_changes_nothing():
    s = _slave()
    plant, before = s.plant, _dump(s._get_fmu_state())
    s._set_fmu_state(_GuidPlant._fmu_state_from_bytes(b"\x80\x04junk"))
    assert s.plant is plant and _dump(s._get_fmu_state()) == before
    assert _errors(s) == [
        "s: setting the FMU state failed, nothing changed: "
        "FMU state: an FMU state in the old pickle format of earlier ftq-fmu FMUs: refused"
    ]


BAD_SLAVE_STATES = {
    "short_x": (lambda st, ix: st["cores"]["plant"]["x"].pop(), r"'plant': field 'Plant\.x': expected 12 entries"),
    "no_rng": (lambda st, ix: st["cores"]["plant"].pop("_rng"), r"'plant': Plant: .*missing \['_rng'\]"),
    "str_m": (lambda st, ix: st["block"]["_x"].__setitem__(ix["m"], "2"), "the value of 'm' is str; it must be float"),
    "short_values": (lambda st, ix: st["block"]["_x"].pop(), r"'_x' holds (\d+) values; this FMU has (?!\1)\d+"),
    "str_time": (lambda st, ix: st["block"].__setitem__("time", "0"), "the field 'time' is str; it must be float"),
    "float_k": (lambda st, ix: st["block"].__setitem__("_k", 1.0), "the field '_k' is float; it must be int or None"),
    "other_core": (
        lambda st, ix: st["cores"].__setitem__("ctrl", {}),
        r"it holds the attributes \['ctrl', 'plant'\]; build makes \['plant'\]",
    ),
    "config": (lambda st, ix: st["attributes"].__setitem__("_config", 1), r"build makes \['plant'\]"),
    "twice": (lambda st, ix: st["rebuilt"].append("plant"), "named twice"),
    "bad_seed": (lambda st, ix: st["block"]["_x"].__setitem__(ix["noise_seed"], -1), "noise seed must be >= 0"),
    "big_seed": (
        lambda st, ix: st["block"]["_x"].__setitem__(ix["noise_seed"], 2**40),
        "the value of 'noise_seed' is 1099511627776, outside a 32-bit integer",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_SLAVE_STATES))
def test_setting_a_state_that_does_not_fit_logs_the_field_and_changes_nothing(case):
    mutate, match = BAD_SLAVE_STATES[case]
    s = _slave()
    state = json.loads(_dump(s._get_fmu_state()))
    mutate(state, s._index)
    victim = _slave(steps=7)
    plant, before = victim.plant, _dump(victim._get_fmu_state())
    victim._set_fmu_state(state)
    victim._set_fmu_state(_GuidPlant._fmu_state_from_bytes(_GuidPlant._fmu_state_to_bytes(state)))
    assert victim.plant is plant and _dump(victim._get_fmu_state()) == before
    errors = _errors(victim)
    assert len(errors) == 2 and all(re.search(match, e) for e in errors), errors
    assert victim.do_step(7 * H, H)  # and it steps on


class _Unsaveable(FtqPlant):
    _guid = GUID

    def build(self, p):
        super().build(p)
        self.lock = threading.Lock()  # neither plain, nor with state(), nor callable


def test_an_attribute_that_cannot_be_saved_fails_the_get_with_a_logged_error():
    s = _slave(_Unsaveable)
    got = s._get_fmu_state()
    assert isinstance(got, InvalidState) and "'lock'" in got.reason
    assert _Unsaveable._fmu_state_to_bytes(got) == b""
    assert len(_errors(s)) == 1 and "'lock'" in _errors(s)[0] and "cannot be saved" in _errors(s)[0]
    s._set_fmu_state(got)  # refused, logged, nothing changed
    assert len(_errors(s)) == 2 and s.do_step(20 * H, H)


def test_a_state_taken_before_build_restores_an_unbuilt_slave():
    s = _GuidPlant(instance_name="s", resources=None)
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    early = s._get_fmu_state()
    assert early["cores"] == {} and early["attributes"] == {} and early["rebuilt"] == []
    s.exit_initialization_mode()
    assert s.do_step(0.0, H)
    s._set_fmu_state(_GuidPlant._fmu_state_from_bytes(_GuidPlant._fmu_state_to_bytes(early)))
    assert not hasattr(s, "plant") and s._initializing and not _errors(s)
    s.exit_initialization_mode()
    assert s.do_step(0.0, H)


def test_the_guid_comes_from_the_interface_file_once_per_class(tmp_path):
    (tmp_path / INTERFACE_FILE).write_text("ftq-fmu interface 1\nguid {abc-123}\nvar 0 Real parameter fixed 1\n")

    class Read(FtqPid):
        pass

    class Missing(FtqPid):
        pass

    assert "_guid" not in vars(Read)
    Read(instance_name="a", resources=str(tmp_path))
    Missing(instance_name="b", resources=str(tmp_path / "nowhere"))
    assert Read._guid == "{abc-123}" and Missing._guid == ""
    (tmp_path / INTERFACE_FILE).write_text("ftq-fmu interface 1\nguid {changed}\n")
    Read(instance_name="c", resources=str(tmp_path))
    assert Read._guid == "{abc-123}"  # read once per class
    s = _started_slave(Read, "FtqPid")
    blob = Read._fmu_state_to_bytes(s._get_fmu_state())
    assert _frame_parts(blob)[2] == "{abc-123}"
    assert isinstance(Missing._fmu_state_from_bytes(blob), InvalidState)
    assert not isinstance(Read._fmu_state_from_bytes(blob), InvalidState)


def test_block_carries_no_pickle():
    import ftq_fmu.fmu.block as block

    source = Path(block.__file__).read_text()
    assert "import pickle" not in source and "pickle.loads" not in source and "pickle" not in vars(block)
