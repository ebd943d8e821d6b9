"""FMUs that never crash their host: hostile hosts (issue "FMUs that never crash their host").

The hosts are ``tests/hosts/fmi2_guard_host.c`` and ``fmi3_guard_host.c`` (compiled once per
session; see their headers for the cases and the lines they print), run as subprocesses: a crash
fails one test, naming the signal, and never kills pytest.  They run with ``BARE_ENV`` (no Python in
the process: the FMU starts the interpreter it carries) or, for the thread cases, also compiled as a
library that a Python process calls through ctypes (the FMU then runs in the host's interpreter).
What is asserted, for FMI 2.0 and FMI 3.0:

1. resource locations: an FMU under folders whose names hold a non-ASCII letter, a 4-byte UTF-8
   character, a space, ``#``, ``%``, ``[``, ``,``, quotes instantiates and gives the bits of the
   same FMU in a plain folder, for every URI form (``file:///``, ``file:/``, ``file://localhost/``,
   with and without a trailing slash, percent-encoded and, where valid, raw); malformed locations
   give a NULL instance and an error message; the C locale (no setlocale) changes nothing; fmpy
   runs every FMU from a non-ASCII folder with the results of a plain one;
2. bad instantiate arguments: a NULL instance and, where there is a logger, an error message;
3. every call checked: a bad call returns fmi2Error / fmi3Error (3), and the instance then steps
   to the outputs of one that never saw it; a NULL instance is an error everywhere;
4. threads: instances made at the same moment on two threads, stepped at the same time on their
   threads (the bits of a sequential run), made on a thread that then exits;
5. the review's cases: FMI 3.0 nValues = SIZE_MAX (an error, not a read past the values), strings
   that are not UTF-8 (an error, not pythonfmu's fatal), FMU states freed with their instance (4200
   instances each leaving a state), fmi*FreeFMU*state leaving NULL in the caller's pointer, and a
   state set into an instance putting it in the phase the state was taken in.
"""

from __future__ import annotations

import os
import pickle
import signal
import struct
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from builds import built
from c_host import BARE_ENV, compile_guard_host, real_outputs, unzip
from fmpy import read_model_description

from ftq_fmu.fmu.build import SPECS, c_compiler

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="no C compiler (cc) for the hosts and the loader")

ERROR = 3  # fmi2Error, fmi3Error
TIMEOUT = 30  # s: every case runs in well under a second
NAMES = tuple(SPECS)  # every FMU the project builds

# -- the FMUs and the hosts ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def fmu_files(build_kind) -> dict[int, dict[str, Path]]:
    """{fmi: {name: FMU}} of one build (every case runs on the everyday and the portable FMUs)."""
    return {fmi: {p.stem: p for p in built(build_kind, fmi)} for fmi in (2, 3)}


@pytest.fixture(scope="session")
def hosts(tmp_path_factory) -> dict[tuple[int, str], Path]:
    """(fmi, "c"): the executable; (fmi, "python"): the library a Python process runs it from."""
    out = tmp_path_factory.mktemp("guard_hosts")
    cc = c_compiler()
    found = {}
    for fmi in (2, 3):
        found[fmi, "c"] = compile_guard_host(out / f"fmi{fmi}_guard_host", cc, fmi)
        found[fmi, "python"] = compile_guard_host(out / f"fmi{fmi}_guard_host.so", cc, fmi, library=True)
    return found


@dataclass(frozen=True)
class Fmu:
    """An unzipped FMU as the hosts take it: folder, model identifier, GUID (or token), the value
    references of its Real (Float64) outputs and inputs."""

    fmi: int
    dir: Path
    model: str
    guid: str
    outs: str
    ins: str

    def args(self) -> list[str]:
        return [str(self.dir), self.model, self.guid, self.outs, self.ins]


def unzipped(fmu_file: Path, dest: Path, fmi: int) -> Fmu:
    md = read_model_description(str(fmu_file))
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type in ("Real", "Float64")]
    return Fmu(
        fmi,
        unzip(fmu_file, dest),
        md.coSimulation.modelIdentifier,
        md.guid,
        ",".join(str(v.valueReference) for v in real_outputs(md)),
        ",".join(str(v.valueReference) for v in inputs) or "-",
    )


@pytest.fixture(scope="module")
def plain(fmu_files, tmp_path_factory):
    """plain(fmi, name): that FMU unzipped once under a plain ASCII folder."""
    root = tmp_path_factory.mktemp("plain")
    cache: dict = {}

    def get(fmi: int, name: str) -> Fmu:
        if (fmi, name) not in cache:
            cache[fmi, name] = unzipped(fmu_files[fmi][name], root / f"fmi{fmi}" / name, fmi)
        return cache[fmi, name]

    return get


LIBRARY_RUNNER = """
import ctypes, os, sys
lib = ctypes.CDLL(sys.argv[1])
args = [os.fsencode(a) for a in sys.argv[1:]]
argv = (ctypes.c_char_p * (len(args) + 1))(*args, None)
sys.exit(lib.guard_main(len(args), argv))
"""


@dataclass
class Run:
    """One run of a guard host: its exit, its lines, its log."""

    returncode: int | None  # None: it hung and was killed
    stdout: str
    stderr: str
    timeout: float

    @property
    def lines(self) -> list[list[str]]:
        return [line.split(" ") for line in self.stdout.splitlines()]

    def outcome(self) -> str:
        if self.returncode is None:
            return f"hung (killed after {self.timeout:g} s)"
        if self.returncode < 0:
            return f"killed by {signal.Signals(-self.returncode).name}"
        return f"exit {self.returncode}"

    def describe(self) -> str:
        out = "\n".join(self.stdout.splitlines()[-30:])
        err = "\n".join(self.stderr.splitlines()[-40:])
        return f"{self.outcome()}\n--- stdout (end) ---\n{out}\n--- stderr (end) ---\n{err}"

    def statuses(self, function: str) -> list[str]:
        return [w[2] for w in self.lines if len(w) >= 3 and w[0] == "status" and w[1] == function]

    def probes(self) -> list[tuple[str, str, str]]:
        """(function, label, status) of each labelled status line ("status <function> <n> <label>")."""
        return [(w[1], w[3], w[2]) for w in self.lines if len(w) == 4 and w[0] == "status"]

    def values(self, label: str) -> str | None:
        found = [w[2] for w in self.lines if len(w) >= 3 and w[0] == "values" and w[1] == label]
        return found[-1] if found else None

    def outputs(self, label: str) -> str | None:
        found = [w[2] for w in self.lines if len(w) >= 3 and w[0] == "outputs" and w[1] == label]
        return found[-1] if found else None

    def instance(self, label: str) -> str | None:
        found = [w[2] for w in self.lines if len(w) >= 3 and w[0] == "instance" and w[1] == label]
        return found[-1] if found else None

    def logs(self, instance: str | None = None) -> list[tuple[int, str]]:
        """(status, message) of the log lines (of ``instance``: its name or environment)."""
        return [(s, m) for name, s, m in self.log_lines() if instance is None or name == instance]

    def log_lines(self) -> list[tuple[str, int, str]]:
        """(instance name or environment, status, message) of every log line."""
        found = []
        for line in self.stderr.splitlines():
            if line.startswith("log ["):
                name, _, rest = line[5:].partition("] status ")
                code, _, message = rest.partition(" ")
                if code.lstrip("-").isdigit():
                    found.append((name, int(code), message))
        return found

    def survived(self) -> None:
        """No signal, no hang, exit 0, the case ran to its end."""
        assert self.returncode == 0 and "done" in self.stdout.splitlines(), self.describe()


def run_host(hosts, fmu: Fmu, case: str, *args: str, env: dict | None = None, host: str = "c", timeout=TIMEOUT):
    """The guard host of ``fmu``'s FMI version on one case: "c" the executable (no Python in the
    process), "python" its library called from this Python's interpreter through ctypes."""
    exe = hosts[fmu.fmi, host]
    cmd = [str(exe), case, *fmu.args(), *map(str, args)]
    if host == "python":
        cmd = [sys.executable, "-I", "-c", LIBRARY_RUNNER, *cmd]
    try:
        proc = subprocess.run(cmd, capture_output=True, env=env or BARE_ENV, timeout=timeout)
    except subprocess.TimeoutExpired as e:
        out, err = (x.decode(errors="replace") if x else "" for x in (e.stdout, e.stderr))
        return Run(None, out, err, timeout)
    return Run(proc.returncode, proc.stdout.decode(errors="replace"), proc.stderr.decode(errors="replace"), timeout)


@pytest.fixture(scope="module")
def reference(hosts, plain):
    """reference(fmi, name): the outputs after initialisation and 10 steps of an instance that never
    saw a bad call (the guard host's case ``call none`` in a plain folder)."""
    cache: dict = {}

    def get(fmi: int, name: str = "FtqPlant") -> str:
        if (fmi, name) not in cache:
            run = run_host(hosts, plain(fmi, name), "call", "none")
            run.survived()
            cache[fmi, name] = run.outputs("probe")
            assert cache[fmi, name], run.describe()
        return cache[fmi, name]

    return get


# -- 1. resource locations --------------------------------------------------------------------------

#: id: (folder name, whether its raw UTF-8 bytes are a valid URI (IRI) path as they are)
FOLDERS = {
    "umlaut": ("müller", True),
    "g_clef": ("clef𝄞", True),  # a 4-byte UTF-8 character
    "space": ("with space", False),
    "hash": ("a#b", False),
    "percent": ("x%41y", False),  # %41 is "A": a location decoded twice, or not at all, misses it
    "percent_format": ("%s%d", False),  # a printf format: an FMU passing the path as a log format
    "bracket": ("a[b]", False),
    "comma": ("a,b", True),
    "single_quote": ("it's", True),
    "double_quote": ('say "hi"', False),
}

UNRESERVED = frozenset(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-._~/")


def percent_encoded(path: str) -> str:
    """RFC 3986: every byte outside the unreserved characters and ``/`` as %XX, upper case."""
    return "".join(chr(b) if b in UNRESERVED else f"%{b:02X}" for b in os.fsencode(path))


def uri_forms(resources: Path, raw: bool) -> list[tuple[str, str]]:
    """(label, URI) of the resources folder in every form a host may pass."""
    forms = []
    for kind in ("encoded", "raw") if raw else ("encoded",):
        path = percent_encoded(str(resources)) if kind == "encoded" else str(resources)
        for prefix in ("file://", "file:", "file://localhost"):
            for slash in ("", "/"):
                forms.append((f"{prefix}<{kind}>{slash}", f"{prefix}{path}{slash}"))
    return forms


def resource_failure(run: Run, expected: str) -> str | None:
    """What went wrong in a ``resource`` run of one location (loc0), None if nothing."""
    got, bits = run.instance("loc0"), run.outputs("loc0")
    if run.returncode != 0 or "done" not in run.stdout.splitlines():
        return f"{run.outcome()} (instance {got or 'never returned'})"
    if got != "OK":
        return f"instance NULL ({'; '.join(m for s, m in run.logs('loc0') if s >= ERROR)[:300]})"
    if bits != expected:
        return f"outputs {bits} differ from the plain folder's"
    return None


@pytest.fixture(scope="module")
def resource_reference(hosts, plain):
    """resource_reference(fmi): the plant's outputs after 10 steps from a plain folder (case resource)."""
    cache: dict = {}

    def get(fmi: int) -> str:
        if fmi not in cache:
            fmu = plain(fmi, "FtqPlant")
            where = f"file://{percent_encoded(str(fmu.dir / 'resources'))}" if fmi == 2 else f"{fmu.dir}/resources/"
            run = run_host(hosts, fmu, "resource", 10, where, env={**BARE_ENV, "GUARD_SETLOCALE": ""})
            run.survived()
            cache[fmi] = run.outputs("loc0")
            assert cache[fmi], run.describe()
        return cache[fmi]

    return get


@pytest.mark.parametrize("folder", FOLDERS)
def test_fmi2_resource_uri_forms_in_special_folders(hosts, fmu_files, resource_reference, tmp_path, folder):
    """Every form of fmuResourceLocation (percent-encoded, and raw where that is a valid IRI) of a
    folder with special characters: instantiate succeeds and 10 steps give the plain folder's bits
    (each form in a process of its own, logging on, setlocale(LC_ALL, "") in C.UTF-8)."""
    name, raw = FOLDERS[folder]
    fmu = unzipped(fmu_files[2]["FtqPlant"], tmp_path / name / "FtqPlant", 2)
    env = {**BARE_ENV, "GUARD_SETLOCALE": "", "GUARD_LOGGING": "1"}
    failures, last = [], None
    for label, uri in uri_forms(fmu.dir / "resources", raw):
        run = run_host(hosts, fmu, "resource", 10, uri, env=env)
        failure = resource_failure(run, resource_reference(2))
        if failure:
            failures.append(f"{label}: {failure}")
            last = run
    assert not failures, "\n".join(failures) + "\n--- the last that failed ---\n" + last.describe()


BAD_LOCATIONS = {
    "null": lambda d: "@NULL",
    "http": lambda d: "http://host/x",
    "relative": lambda d: "resources",
    "no_such_folder": lambda d: "file:///no/such/folder",
    "a_file": lambda d: f"file://{percent_encoded(str(d / 'modelDescription.xml'))}",
}


@pytest.mark.parametrize("case", BAD_LOCATIONS)
def test_fmi2_bad_resource_location_gives_null_and_a_message(hosts, plain, case):
    fmu = plain(2, "FtqPlant")
    run = run_host(hosts, fmu, "resource", 10, BAD_LOCATIONS[case](fmu.dir))
    run.survived()
    assert run.instance("loc0") == "NULL", run.describe()
    assert any(s == ERROR for s, _ in run.logs("loc0")), f"no error logged for loc0\n{run.describe()}"


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("env", ["bare_env", "no_lang"])
def test_non_ascii_folder_in_the_c_locale(hosts, fmu_files, resource_reference, tmp_path, fmi, env):
    """A host that never calls setlocale (the C locale), no Python in the process (the FMU starts the
    interpreter it carries from its own non-ASCII folder): it runs, with the plain folder's bits."""
    fmu = unzipped(fmu_files[fmi]["FtqPlant"], tmp_path / "müller" / "clef𝄞" / "FtqPlant", fmi)
    resources = fmu.dir / "resources"
    where = f"file://{percent_encoded(str(resources))}" if fmi == 2 else f"{resources}/"
    run_env = BARE_ENV if env == "bare_env" else {"PATH": BARE_ENV["PATH"]}
    run = run_host(hosts, fmu, "resource", 10, where, env=run_env)
    run.survived()
    assert run.instance("loc0") == "OK", run.describe()
    assert run.outputs("loc0") == resource_reference(fmi), run.describe()


def test_a_message_holding_a_printf_directive_reaches_a_printf_logger_as_text(hosts, fmu_files, reference, tmp_path):
    """FMI 2.0 loggers take a printf format: pythonfmu passes its messages as the format, and a
    message that holds the FMU's folder ("%s%n" in it: the carried interpreter's prefix, logged with
    logging on) made the host's printf read arguments that are not there.  The loader relays them as
    text: no signal, the same bits, and the folder's name verbatim in the log."""
    fmu = unzipped(fmu_files[2]["FtqPlant"], tmp_path / "fmt %s%n%s%n" / "FtqPlant", 2)
    run = run_host(hosts, fmu, "call", "none", env={**BARE_ENV, "GUARD_LOGGING": "1"})
    run.survived()
    assert run.outputs("probe") == reference(2), run.describe()
    assert any("fmt %s%n%s%n/FtqPlant/resources/python" in m for _, m in run.logs()), run.describe()


@pytest.mark.parametrize("folder", FOLDERS)
def test_fmi3_resource_path_in_special_folders(hosts, fmu_files, resource_reference, tmp_path, folder):
    """FMI 3.0's resourcePath, a native path with its trailing slash, of a folder with special
    characters: instantiate succeeds, the plain folder's bits (logging on, setlocale in C.UTF-8)."""
    name, _ = FOLDERS[folder]
    fmu = unzipped(fmu_files[3]["FtqPlant"], tmp_path / name / "FtqPlant", 3)
    env = {**BARE_ENV, "GUARD_SETLOCALE": "", "GUARD_LOGGING": "1"}
    run = run_host(hosts, fmu, "resource", 10, f"{fmu.dir}/resources/", env=env)
    failure = resource_failure(run, resource_reference(3))
    assert not failure, f"{failure}\n{run.describe()}"


def test_fmi3_null_resource_path_gives_null_and_a_message(hosts, plain):
    """The FMU needs its resources (its Python code): a NULL resourcePath is a NULL instance, said."""
    run = run_host(hosts, plain(3, "FtqPlant"), "resource", 10, "@NULL")
    run.survived()
    assert run.instance("loc0") == "NULL", run.describe()
    assert any(s == ERROR for s, _ in run.logs("loc0")), f"no error logged for loc0\n{run.describe()}"


FMPY_RUN = """
import sys
import numpy as np
import fmpy
fmu, dest, out = sys.argv[1:4]
result = fmpy.simulate_fmu(fmpy.extract(fmu, dest), stop_time=0.05)
np.save(out, result)
"""


def fmpy_run(fmu_file: Path, dest: Path, out: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-c", FMPY_RUN, str(fmu_file), str(dest), str(out)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", NAMES)
def test_fmpy_simulates_an_fmu_extracted_into_a_non_ascii_folder(fmu_files, tmp_path, fmi, name):
    """``fmpy.extract(fmu, '<tmp>/müller/x')`` then ``fmpy.simulate_fmu(that folder)``, each in a
    process of its own: exit 0 and the results of the same FMU extracted into a plain folder."""
    results = {}
    for kind, dest in (("plain", tmp_path / "plain" / "x"), ("non-ASCII", tmp_path / "müller" / "x")):
        out = tmp_path / f"{kind}.npy"
        proc = fmpy_run(fmu_files[fmi][name], dest, out)
        code = proc.returncode
        outcome = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit {code}"
        assert code == 0, f"{kind} folder: {outcome}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
        results[kind] = np.load(out)
    plain_, other = results["plain"], results["non-ASCII"]
    assert plain_.dtype == other.dtype and plain_.tobytes() == other.tobytes()


# -- 2. instantiate arguments -----------------------------------------------------------------------

INSTANTIATE = {2: ["null_name", "null_functions", "null_logger", "model_exchange", "wrong_guid", "null_guid"]}
INSTANTIATE[3] = ["null_name", "wrong_token", "null_token", "model_exchange"]
NO_LOGGER = {"null_functions", "null_logger"}  # nothing to log through


@pytest.mark.parametrize(
    "fmi,variant", [(fmi, v) for fmi, variants in INSTANTIATE.items() for v in variants], ids=lambda x: str(x)
)
def test_bad_instantiate_arguments_give_null(hosts, plain, reference, fmi, variant):
    """A NULL instance (logged as an error where there is a logger), never a signal; a good instance
    made afterwards in the same process runs to the usual outputs."""
    run = run_host(hosts, plain(fmi, "FtqPlant"), "instantiate", variant)
    run.survived()
    assert run.instance("probe") == "NULL", run.describe()
    if variant not in NO_LOGGER:
        errors = [m for name, s, m in run.log_lines() if s == ERROR and name != "good"]
        assert errors, f"no error logged\n{run.describe()}"
    assert run.outputs("good") == reference(fmi), run.describe()


@pytest.mark.parametrize("variant", ["ok", "terminate_then_free"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_an_instance_freed_before_initialisation(hosts, plain, reference, fmi, variant):
    """An instance freed right after instantiate ("ok"), or after a refused terminate (not allowed
    before initialisation): freeing it is allowed there and crashes nothing; a good instance runs."""
    run = run_host(hosts, plain(fmi, "FtqPlant"), "instantiate", variant)
    run.survived()
    assert run.instance("probe") == "OK", run.describe()
    if variant == "terminate_then_free":
        assert run.statuses(f"fmi{fmi}Terminate") == [str(ERROR)], run.describe()
    assert run.outputs("good") == reference(fmi), run.describe()


# -- 3. every call checked --------------------------------------------------------------------------

FMI3_NAMES = {
    "fmi2SetReal": "fmi3SetFloat64",
    "fmi2GetReal": "fmi3GetFloat64",
    "fmi2SetInteger": "fmi3SetInt32",
    "fmi2DoStep": "fmi3DoStep",
    "fmi2SerializeFMUstate": "fmi3SerializeFMUState",
    "fmi2DeSerializeFMUstate": "fmi3DeserializeFMUState",
}

#: row of the guard host's case ``call``: {function (FMI 2.0 name): the statuses it must return}
CALL_ROWS = {
    "set_unknown": {"fmi2SetReal": [ERROR] * 10},
    "get_unknown": {"fmi2GetReal": [ERROR] * 10},
    "set_output": {"fmi2SetReal": [ERROR]},
    "set_integer_on_real": {"fmi2SetInteger": [ERROR]},
    "null_vr_set": {"fmi2SetReal": [ERROR]},
    "null_vr_get": {"fmi2GetReal": [ERROR]},
    "null_values_set": {"fmi2SetReal": [ERROR]},
    "null_values_get": {"fmi2GetReal": [ERROR]},
    "zero_null": {"fmi2SetReal": [0], "fmi2GetReal": [0]},
    "step_before_init": {"fmi2DoStep": [ERROR, ERROR]},  # after instantiate, in initialization mode
    "step_h0": {"fmi2DoStep": [ERROR]},
    "step_hneg": {"fmi2DoStep": [ERROR]},
    "step_hnan": {"fmi2DoStep": [ERROR]},
    "step_tnan": {"fmi2DoStep": [ERROR]},
    "step_tinf": {"fmi2DoStep": [ERROR]},
    "ser_small": {"fmi2SerializeFMUstate": [ERROR]},
    "deser_garbage": {"fmi2DeSerializeFMUstate": [ERROR]},
    "deser_truncated": {"fmi2DeSerializeFMUstate": [ERROR]},
    "deser_flipped": {"fmi2DeSerializeFMUstate": [ERROR]},
}
CALL_CASES = [(2, row) for row in CALL_ROWS] + [(3, row) for row in CALL_ROWS] + [(3, "nvalues_short")]


def expected_statuses(fmi: int, row: str) -> dict[str, list[int]]:
    if row == "nvalues_short":  # FMI 3.0 only: nValues smaller than the value references ask for
        return {"fmi3GetFloat64": [ERROR]}
    return {FMI3_NAMES[f] if fmi == 3 else f: s for f, s in CALL_ROWS[row].items()}


def assert_still_works(run: Run, expected: str, label: str = "probe") -> None:
    lifecycle = [" ".join(w) for w in run.lines if w[0] == "life"]
    assert run.outputs(label) == expected, (
        f"afterwards the instance does not give the outputs of one that never saw the bad call: "
        f"{run.outputs(label)} (calls not OK: {lifecycle})\n{run.describe()}"
    )


@pytest.mark.parametrize("fmi,row", CALL_CASES, ids=lambda x: str(x))
def test_a_bad_call_is_an_error_and_the_instance_still_works(hosts, plain, reference, fmi, row):
    run = run_host(hosts, plain(fmi, "FtqPlant"), "call", row)
    run.survived()
    for function, statuses in expected_statuses(fmi, row).items():
        assert run.statuses(function) == [str(s) for s in statuses], f"{function}\n{run.describe()}"
    assert "state returned" not in run.stdout, run.describe()
    if row == "ser_small":
        assert "guard intact" in run.stdout.splitlines(), f"written past the 16-byte buffer\n{run.describe()}"
    assert_still_works(run, reference(fmi))


@pytest.mark.parametrize("fmi", [2, 3])
def test_another_fmus_state_is_refused(hosts, plain, reference, tmp_path, fmi):
    """The plant's valid serialized state given to the differentiator: an error, and the
    differentiator then runs as if it had never seen it."""
    state = tmp_path / "plant.state"
    saved = run_host(hosts, plain(fmi, "FtqPlant"), "call", "save_state", state)
    saved.survived()
    run = run_host(hosts, plain(fmi, "FtqDifferentiator"), "call", "deser_file", state)
    run.survived()
    function = FMI3_NAMES["fmi2DeSerializeFMUstate"] if fmi == 3 else "fmi2DeSerializeFMUstate"
    assert run.statuses(function) == [str(ERROR)], run.describe()
    assert_still_works(run, reference(fmi, "FtqDifferentiator"))


class _Touch:
    """Unpickled, it runs ``touch <marker>``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch '{self.marker}'",))


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_pickle_given_as_a_state_runs_nothing(hosts, plain, reference, tmp_path, fmi):
    """A file holding a Python pickle that would run a command when loaded, given to
    fmi2DeSerializeFMUstate: an error, the command never runs, the instance still works."""
    marker = tmp_path / "marker"
    evil = tmp_path / "evil.state"
    evil.write_bytes(pickle.dumps(_Touch(marker), protocol=4))
    run = run_host(hosts, plain(fmi, "FtqPlant"), "call", "deser_file", evil)
    ran = marker.exists()
    run.survived()
    assert not ran, f"deserializing the state ran the pickle's command (the marker exists)\n{run.describe()}"
    function = FMI3_NAMES["fmi2DeSerializeFMUstate"] if fmi == 3 else "fmi2DeSerializeFMUstate"
    assert run.statuses(function) == [str(ERROR)], run.describe()
    assert_still_works(run, reference(fmi))


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_valid_state_round_trip(hosts, plain, reference, fmi):
    """get, serialize, step on, deserialize, set: OK everywhere, the saved outputs back, and stepping
    on from there the outputs of the run that never stopped."""
    run = run_host(hosts, plain(fmi, "FtqPlant"), "call", "roundtrip")
    run.survived()
    v = "FMUState" if fmi == 3 else "FMUstate"
    deserialize = "fmi3DeserializeFMUState" if fmi == 3 else "fmi2DeSerializeFMUstate"
    for function in (f"fmi{fmi}Get{v}", f"fmi{fmi}Serialized{v}Size", f"fmi{fmi}Serialize{v}", deserialize):
        assert run.statuses(function) == ["0"], f"{function}\n{run.describe()}"
    assert run.statuses(f"fmi{fmi}Set{v}") == ["0"] and run.statuses(f"fmi{fmi}Free{v}") == ["0", "0"]
    assert run.outputs("saved") and run.outputs("restored") == run.outputs("saved") != run.outputs("later")
    assert_still_works(run, reference(fmi))


NULL_FUNCTIONS = {
    2: """fmi2SetDebugLogging fmi2SetupExperiment fmi2EnterInitializationMode fmi2ExitInitializationMode
    fmi2Terminate fmi2Reset fmi2GetReal fmi2GetInteger fmi2GetBoolean fmi2GetString fmi2SetReal fmi2SetInteger
    fmi2SetBoolean fmi2SetString fmi2GetFMUstate fmi2SetFMUstate fmi2FreeFMUstate fmi2SerializedFMUstateSize
    fmi2SerializeFMUstate fmi2DeSerializeFMUstate fmi2GetDirectionalDerivative fmi2SetRealInputDerivatives
    fmi2GetRealOutputDerivatives fmi2DoStep fmi2CancelStep fmi2GetStatus fmi2GetRealStatus fmi2GetIntegerStatus
    fmi2GetBooleanStatus fmi2GetStringStatus fmi2FreeInstance""".split(),
    3: """fmi3SetDebugLogging fmi3EnterInitializationMode fmi3ExitInitializationMode fmi3EnterEventMode
    fmi3Terminate fmi3Reset fmi3GetFloat32 fmi3GetFloat64 fmi3GetInt8 fmi3GetUInt8 fmi3GetInt16 fmi3GetUInt16
    fmi3GetInt32 fmi3GetUInt32 fmi3GetInt64 fmi3GetUInt64 fmi3GetBoolean fmi3GetString fmi3GetBinary
    fmi3GetClock fmi3SetFloat32 fmi3SetFloat64 fmi3SetInt8 fmi3SetUInt8 fmi3SetInt16 fmi3SetUInt16 fmi3SetInt32
    fmi3SetUInt32 fmi3SetInt64 fmi3SetUInt64 fmi3SetBoolean fmi3SetString fmi3SetBinary fmi3SetClock
    fmi3GetNumberOfVariableDependencies fmi3GetVariableDependencies fmi3GetFMUState fmi3SetFMUState
    fmi3FreeFMUState fmi3SerializedFMUStateSize fmi3SerializeFMUState fmi3DeserializeFMUState
    fmi3GetDirectionalDerivative fmi3GetAdjointDerivative fmi3EnterConfigurationMode fmi3ExitConfigurationMode
    fmi3GetIntervalDecimal fmi3GetIntervalFraction fmi3GetShiftDecimal fmi3GetShiftFraction
    fmi3SetIntervalDecimal fmi3SetIntervalFraction fmi3SetShiftDecimal fmi3SetShiftFraction
    fmi3EvaluateDiscreteStates fmi3UpdateDiscreteStates fmi3EnterContinuousTimeMode fmi3CompletedIntegratorStep
    fmi3SetTime fmi3SetContinuousStates fmi3GetContinuousStateDerivatives fmi3GetEventIndicators
    fmi3GetContinuousStates fmi3GetNominalsOfContinuousStates fmi3GetNumberOfEventIndicators
    fmi3GetNumberOfContinuousStates fmi3EnterStepMode fmi3GetOutputDerivatives fmi3DoStep
    fmi3ActivateModelPartition fmi3FreeInstance""".split(),
}


@pytest.mark.parametrize("when", ["before", "after"])
@pytest.mark.parametrize("function", NULL_FUNCTIONS[2] + NULL_FUNCTIONS[3])
def test_a_null_instance_is_an_error(hosts, plain, reference, function, when):
    """``function`` called with a NULL instance (and otherwise valid arguments) before any instance
    exists ("before") or while one is live ("after"): an error (fmi*FreeInstance: nothing), and then
    the instance runs to the usual outputs."""
    fmi = 3 if function.startswith("fmi3") else 2
    run = run_host(hosts, plain(fmi, "FtqPlant"), "null", when, function)
    run.survived()
    assert run.statuses(function) == ["void" if function.endswith("FreeInstance") else str(ERROR)], run.describe()
    assert_still_works(run, reference(fmi))


# -- 4. threads -----------------------------------------------------------------------------------

HOSTS = ["c", "python"]  # no Python in the process (BARE_ENV); the host's own interpreter (ctypes)
RACE_PROCESSES = 20  # fresh processes: each races the first start of the runtime


def pair(plain, fmi: int, kind: str) -> tuple[Fmu, Fmu]:
    return plain(fmi, "FtqPlant"), plain(fmi, "FtqDifferentiator" if kind == "different" else "FtqPlant")


@pytest.mark.parametrize("host", HOSTS)
@pytest.mark.parametrize("kind", ["different", "same"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_two_instances_made_at_the_same_moment_on_two_threads(hosts, plain, fmi, kind, host):
    """(a) the plant and the differentiator, (b) the plant twice, instantiated on two threads released
    by one barrier, in 20 fresh processes: no signal, both instances non-NULL."""
    a, b = pair(plain, fmi, kind)
    for attempt in range(RACE_PROCESSES):
        run = run_host(hosts, a, "threads", "race", 1, 0, *b.args(), host=host)
        assert run.returncode == 0, f"process {attempt + 1} of {RACE_PROCESSES}: {run.describe()}"
        assert ["try", "0", "OK", "OK", "ok", "ok"] in run.lines, f"process {attempt + 1}: {run.describe()}"
        run.survived()


@pytest.mark.parametrize("host", HOSTS)
@pytest.mark.parametrize("kind", ["different", "same"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_instances_stepped_at_the_same_time_on_their_threads(hosts, plain, fmi, kind, host):
    """(c) two instances made at the same moment, then stepped 200 steps each on their own thread at
    the same time: the bits of the same instances stepped one after the other on one thread."""
    a, b = pair(plain, fmi, kind)
    seq = run_host(hosts, a, "threads", "seq", 1, 200, *b.args(), host=host)
    seq.survived()
    expected = {label: seq.outputs(label) for label in ("A0", "B0")}
    assert all(expected.values()), seq.describe()
    for attempt in range(3):
        run = run_host(hosts, a, "threads", "race", 1, 200, *b.args(), host=host)
        assert run.returncode == 0, f"process {attempt + 1}: {run.describe()}"
        assert ["try", "0", "OK", "OK", "ok", "ok"] in run.lines, f"process {attempt + 1}: {run.describe()}"
        for label in ("A0", "B0"):
            assert run.outputs(label) == expected[label], f"{label}, process {attempt + 1}\n{run.describe()}"
        run.survived()


@pytest.mark.parametrize("host", HOSTS)
@pytest.mark.parametrize("own", ["shared", "own_interpreter"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_instantiated_on_a_thread_that_exits(hosts, plain, reference, fmi, own, host):
    """(d) instantiated on a thread that then exits; stepped, terminated and freed on the main thread
    (also with FTQ_FMU_OWN_INTERPRETER=1, an interpreter of the FMU's own): no abort, exit 0."""
    env = {**BARE_ENV, "FTQ_FMU_OWN_INTERPRETER": "1"} if own == "own_interpreter" else BARE_ENV
    run = run_host(hosts, plain(fmi, "FtqPlant"), "thread_exit", env=env, host=host)
    run.survived()
    assert run.instance("probe") == "OK", run.describe()
    assert_still_works(run, reference(fmi))


# -- 5. the review's cases --------------------------------------------------------------------------


def variable(fmu_file: Path, name: str):
    """The model variable ``name`` of the FMU in ``fmu_file``."""
    found = [v for v in read_model_description(str(fmu_file)).modelVariables if v.name == name]
    assert len(found) == 1, f"{name} in {fmu_file.name}: {len(found)} variables"
    return found[0]


def float_bits(text: str) -> str:
    """Space-separated floats (a start attribute) as the hosts print them: each double's bits in hex."""
    return ",".join(f"{struct.unpack('<Q', struct.pack('<d', float(x)))[0]:016x}" for x in text.split())


SIZE_MAX = 2**64 - 1
GET, SET = "fmi3GetFloat64", "fmi3SetFloat64"
#: probe of the FMI 3.0 host's case ``nvalues``: its labelled calls (function, label, status), in order
NVALUES = {
    "array_right": [(GET, "right", "0"), (SET, "right", "0"), (GET, "after", "0")],
    "array_get_max": [(GET, "right", "0"), (SET, "right", "0"), (GET, "max", "3"), (GET, "after", "0")],
    "array_set_max": [(GET, "right", "0"), (SET, "right", "0"), (SET, "max", "3"), (GET, "after", "0")],
    "output_get_max": [(GET, "right", "0"), (GET, "max", "3")],
    "input_set_max": [(SET, "right", "0"), (SET, "max", "3")],
}


def run_nvalues(hosts, plain, fmu_files, probe: str) -> tuple[Run, str]:
    """The case ``nvalues <probe>`` on the differentiator, whose parameter L is an array of 4 values:
    the run (checked: exit 0, the calls of NVALUES[probe]) and L's start values as bits."""
    array = variable(fmu_files[3]["FtqDifferentiator"], "L")
    count = int(np.prod([d.start for d in array.dimensions]))
    assert count == 4 and array.valueReference == 1, (array.valueReference, count)
    run = run_host(hosts, plain(3, "FtqDifferentiator"), "nvalues", probe, array.valueReference, count)
    run.survived()
    assert run.probes() == NVALUES[probe], run.describe()
    return run, float_bits(array.start)


@pytest.mark.parametrize("probe", [p for p in NVALUES if p != "array_right"])
def test_fmi3_nvalues_size_max_is_an_error(hosts, plain, fmu_files, reference, probe):
    """fmi3GetFloat64 / fmi3SetFloat64 with nValues = SIZE_MAX on the differentiator's first output,
    its first input and its array parameter L (4 values; before initialisation, where it may be set),
    each right after the same call with the right nValues (the list is then known to the loader):
    fmi3Error, said with the nValues, no signal (SIZE_MAX was FMI 2.0's "no nValues" inside the
    loader and reached pythonfmu3: SIGSEGV); L keeps its values, the instance runs to the reference."""
    run, start = run_nvalues(hosts, plain, fmu_files, probe)
    errors = [m for s, m in run.logs("probe") if s == ERROR]
    assert any(f"nValues is {SIZE_MAX}" in m for m in errors), f"no nValues error logged\n{run.describe()}"
    if probe.startswith("array_"):
        assert run.values("array") == run.values("array_after") == start, run.describe()
    assert_still_works(run, reference(3, "FtqDifferentiator"))


def test_fmi3_array_parameter_with_its_number_of_values(hosts, plain, fmu_files, reference):
    """L (value reference 1, 4 values) read and set with nValues = 4 before initialisation, read again
    after it: OK, its start values each time, and the instance runs to the reference's outputs."""
    run, start = run_nvalues(hosts, plain, fmu_files, "array_right")
    assert run.values("array") == start and run.values("array_after") == start, f"start {start}\n{run.describe()}"
    assert not [m for s, m in run.logs() if s >= ERROR], run.describe()
    assert_still_works(run, reference(3, "FtqDifferentiator"))


#: the labels of the byte strings that are not UTF-8 in the hosts' case ``string`` (NOT_UTF8), in order
NOT_UTF8 = ["ff_fe", "overlong", "surrogate", "above_max", "truncated", "continuation"]


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_string_that_is_not_utf8_is_an_error(hosts, plain, fmu_files, reference, fmi):
    """fmi2SetString / fmi3SetString on the differentiator's String parameter ``method`` before
    initialisation, with bytes that are not UTF-8 ("rk\\xff\\xfe", an overlong '/', a surrogate, a
    code point above U+10FFFF, a cut 3-byte character, a lone continuation byte): fmi*Error each,
    refused by the loader as not UTF-8 (pythonfmu answered the first with fmi*Fatal and the instance
    was lost); a well-formed 1 MB string is OK and reads back the same; with ``method`` set to its
    start value again, the instance initialises and steps to the reference's outputs."""
    method = variable(fmu_files[fmi]["FtqDifferentiator"], "method")
    assert method.type == "String" and method.start, (method.type, method.start)
    run = run_host(hosts, plain(fmi, "FtqDifferentiator"), "string", method.valueReference, method.start)
    run.survived()
    set_string = f"fmi{fmi}SetString"
    expected = [(set_string, label, str(ERROR)) for label in NOT_UTF8]
    expected += [(set_string, "big", "0"), (f"fmi{fmi}GetString", "big", "0"), (set_string, "valid", "0")]
    assert run.probes() == expected, run.describe()
    refused = [m for s, m in run.logs("probe") if s == ERROR and "not UTF-8" in m]
    assert len(refused) == len(NOT_UTF8), run.describe()
    assert ["string", "big", "same", str(2**20)] in run.lines, run.describe()
    assert_still_works(run, reference(fmi, "FtqDifferentiator"))


STATE_CYCLES = 4200  # more than the 4096 FMU states the loader holds at once
CYCLES_TIMEOUT = 120  # s: 4200 instances of a Python slave take 6 to 7 s here (TIMEOUT is for cases of a second)


@pytest.mark.parametrize("fmi", [2, 3])
def test_fmu_states_are_freed_with_their_instance(hosts, plain, reference, fmi):
    """4200 cycles in one process of instantiate, setupExperiment and initialisation, fmi*GetFMU*state
    and fmi*FreeInstance, the state never freed by the host: every fmi*GetFMU*state is OK (before the
    fix, an instance's states outlived it: from cycle 4096 on every one failed, "more than 4096 FMU
    states"); an instance made afterwards runs to the reference's outputs."""
    started = time.monotonic()
    run = run_host(hosts, plain(fmi, "FtqPlant"), "cycles", STATE_CYCLES, 1, timeout=CYCLES_TIMEOUT)
    took = f"{STATE_CYCLES} cycles in {time.monotonic() - started:.1f} s"
    run.survived()
    n = str(STATE_CYCLES)
    assert ["cycles", n, "ok", n, "first_failure", "-1", "0"] in run.lines, f"{took}\n{run.describe()}"
    assert run.outputs("good") == reference(fmi), f"{took}\n{run.describe()}"


@pytest.mark.parametrize("fmi", [2, 3])
def test_freeing_a_state_leaves_null_in_the_pointer(hosts, plain, reference, fmi):
    """fmi2FreeFMUstate / fmi3FreeFMUState sets the caller's pointer to NULL, so that freeing through
    the same variable again is OK (it does nothing); a copy of the freed pointer is refused with an
    error (unknown or freed), never dereferenced; the instance then runs to the reference's outputs."""
    run = run_host(hosts, plain(fmi, "FtqPlant"), "call", "free_twice")
    run.survived()
    v = "FMUState" if fmi == 3 else "FMUstate"
    get, free = f"fmi{fmi}Get{v}", f"fmi{fmi}Free{v}"
    expected = [(get, "get", "0"), (free, "first", "0"), (free, "again", "0"), (free, "copy", str(ERROR))]
    assert run.probes() == expected, run.describe()
    assert ["pointer", "NULL"] in run.lines, run.describe()
    assert any("unknown or freed" in m for s, m in run.logs("probe") if s == ERROR), run.describe()
    assert_still_works(run, reference(fmi))


#: the loaders' words for the phase an instance is in once a state of that phase is set into it
PHASE_WORDS = {"instantiated": "after instantiation", "initializing": "in initialisation mode"}


@pytest.mark.parametrize("name", ["FtqPlant", "FtqDifferentiator"])
@pytest.mark.parametrize("via", ["memory", "serialized"])
@pytest.mark.parametrize("when", ["instantiated", "initializing"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_a_state_puts_the_instance_in_the_phase_it_was_taken_in(hosts, plain, reference, fmi, when, via, name):
    """A state taken right after instantiate (or in initialisation mode), as it is or serialized and
    deserialized, set into the same instance after initialisation and 5 steps: OK, and the instance
    is then where the state was taken: a step is refused with fmi*Error (it was fmi2Discard, a step
    of nothing), the calls left of initialisation are OK (setupExperiment and enter only for a state
    from before them; exitInitializationMode), and 10 steps from there give the outputs of an
    instance of the same process that went through instantiate, initialisation and 10 steps."""
    run = run_host(hosts, plain(fmi, name), "phase_state", when, via)
    run.survived()
    v = "FMUState" if fmi == 3 else "FMUstate"
    deserialize = "fmi3DeserializeFMUState" if fmi == 3 else "fmi2DeSerializeFMUstate"
    expected = [("valid_state", "taken", "0"), (deserialize, "taken", "0")] if via == "serialized" else []
    expected += [(f"fmi{fmi}Get{v}", "taken", "0")] if via == "memory" else []
    expected += [(f"fmi{fmi}Set{v}", "taken", "0"), (f"fmi{fmi}DoStep", "after_set", str(ERROR))]
    if when == "instantiated":
        expected += [("fmi2SetupExperiment", "after_set", "0")] if fmi == 2 else []
        expected += [(f"fmi{fmi}EnterInitializationMode", "after_set", "0")]
    expected += [(f"fmi{fmi}ExitInitializationMode", "after_set", "0"), (f"fmi{fmi}Free{v}", "taken", "0")]
    assert run.probes() == expected, run.describe()
    refused = f"fmi{fmi}DoStep is not allowed {PHASE_WORDS[when]}"
    assert any(refused in m for s, m in run.logs("probe") if s == ERROR), f"no {refused!r}\n{run.describe()}"
    assert not [w for w in run.lines if w[0] == "life"], run.describe()  # every other call OK
    direct = run.outputs("direct")
    assert direct == reference(fmi, name), run.describe()
    assert run.outputs("probe") == direct, run.describe()
