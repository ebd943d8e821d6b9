"""The master's native Jacobi step (sspmaster/stepper.py) and stepping on threads.

The C step must be the Python step: the same values bit for bit, the same errors and terminate
requests with the same messages.  On threads, self-contained FMUs get interpreters of their own
(their loaders' link namespaces) and step at once, with results bit-identical to one thread; where
the FMUs share the host's interpreter, threads change nothing and the run says so.
"""

import ctypes
import os
import subprocess
import sys

import numpy as np
import pytest
from test_reliability import faulty_system

import ftq_fmu
from ftq_fmu.systems import REPO, build_system
from sspmaster.algorithm import JacobiAlgorithm
from sspmaster.errors import FmuError, OptionError
from sspmaster.run import simulate

RUN = [sys.executable, str(REPO / "master" / "run.py")]


@pytest.fixture(scope="module")
def system():
    return build_system("system")


def run_with(path, native: bool, threads: int = 1, **kw):
    alg = JacobiAlgorithm(threads=threads, native=native)
    return alg, ftq_fmu.run(path, build=False, algorithm=alg, **kw)


def test_the_native_step_is_the_python_step(system):
    alg, native = run_with(system, True, stop=2.0, variables="all")
    assert alg.native_unused is None and alg.native_links  # the C step, links included
    alg, python = run_with(system, False, stop=2.0, variables="all")
    assert alg.native is None and alg.native_unused == "asked for the Python step"
    assert native.results.columns == python.results.columns
    assert np.array_equal(native.results.data, python.results.data)  # bit for bit


@pytest.mark.parametrize(
    "params,when",
    [({"fault": 1, "fail_at": 0.5}, 0.5), ({"fault": 2, "fail_at": 0.5}, 0.5), ({"fault": 3, "fail_at": 0.5}, 0.51)],
    ids=["discard", "exception", "NaN output (seen at the step's end)"],
)
def test_a_fault_is_the_same_error_through_both_steps(tmp_path, faulty_fmu, params, when):
    d = faulty_system(tmp_path, faulty_fmu, **params)
    errors = []
    for native in (True, False):
        with pytest.raises(FmuError) as info:
            simulate(d, algorithm=JacobiAlgorithm(native=native), variables=["bad.y"])
        errors.append((str(info.value), info.value.component, info.value.time))
        assert np.isfinite(info.value.partial.data).all() and info.value.partial.time[-1] == 0.5
    assert errors[0] == errors[1]
    assert errors[0][1:] == ("bad", when)


def test_a_terminate_request_ends_both_steps_at_the_same_time(stopper_fmu):
    ends = [
        simulate(stopper_fmu, parameters={"FtqStopper.stop_at": 0.1}, step=0.01, algorithm=JacobiAlgorithm(native=n))
        for n in (True, False)
    ]
    assert [r.stopped_by for r in ends] == ["FtqStopper", "FtqStopper"]
    assert ends[0].end_time == ends[1].end_time == pytest.approx(0.1)
    assert np.array_equal(ends[0].results.data, ends[1].results.data)


def test_threads_step_self_contained_fmus_at_once(system, tmp_path):
    """FMUs given interpreters of their own (link namespaces of their own), two lanes, the same bytes:
    by the choice from the project's step costs (the reference and the controller), by the user's
    (--own-interpreter), and with every FMU on an interpreter of its own."""
    csv = {}
    runs = {"serial": ["--threads", "1"], "chosen": ["--threads", "2"]}
    runs["asked"] = ["--threads", "2", "--own-interpreter", "differentiator", "--own-interpreter", "reference"]
    every = ["reference", "plant", "differentiator", "controller"]
    runs["every"] = ["--threads", "2", *[arg for c in every for arg in ("--own-interpreter", c)]]
    owns = {"chosen": {"reference", "controller"}, "asked": {"differentiator", "reference"}, "every": set(every)}
    for name, extra in runs.items():
        out = tmp_path / f"{name}.csv"
        cmd = [*RUN, str(system), "--variables", "all", "-o", str(out), "--stop", "5", *extra]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
        csv[name] = out.read_bytes()
        said = f"{proc.stdout}\n{proc.stderr}"
        if name == "serial":
            continue
        line = [ln for ln in proc.stdout.splitlines() if ln.startswith("stepped on")]
        assert len(line) == 1 and line[0].startswith("stepped on 2 threads: ") and "warning" not in proc.stderr, said
        lanes = line[0].split(": ", 1)[1].removesuffix(" (*: an interpreter of its own)").split("; ")
        placed = [c for lane in lanes for c in lane.split(", ")]
        assert sorted(c.rstrip("*") for c in placed) == sorted(every)
        assert {c.rstrip("*") for c in placed if c.endswith("*")} == owns[name], said
    assert csv["serial"] == csv["chosen"] == csv["asked"] == csv["every"]


def test_an_fmu_failing_on_its_own_interpreter_on_a_thread_ends_the_run_as_a_serial_run_does(system, tmp_path):
    """A reference the plant cannot follow (80 m in 3 s) drives the controller's state reconstruction
    out of its domain at t = 4.192 s.  With the controller on an interpreter of its own, stepped on a
    worker thread, the run ends as the serial run does: exit 3, the FMU's message, and the same
    whole CSV up to the last good point (it died of SIGSEGV there while the interpreter's libc had no
    character tables on that thread)."""
    sets = ["reference.X_end=80", "reference.Y_end=80", "reference.duration=3", "reference.t_begin=3"]
    sets = [arg for value in sets for arg in ("--set", value)]
    runs = {"serial": ["--threads", "1"], "own": ["--threads", "2", "--own-interpreter", "controller"]}
    said, csv = {}, {}
    for name, extra in runs.items():
        out = tmp_path / f"{name}.csv"
        proc = subprocess.run(
            [*RUN, str(system), "-o", str(out), *sets, *extra], capture_output=True, text=True, timeout=600
        )
        assert proc.returncode == 3, (name, proc.returncode, proc.stderr[-2000:])
        said[name] = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
        csv[name] = out.read_bytes()
        assert not list(tmp_path.glob("*.part"))
    assert said["serial"] == said["own"] and len(said["own"]) == 1
    assert "FMU 'controller'" in said["own"][0] and "t = 4.192 s" in said["own"][0]
    assert csv["serial"] == csv["own"]
    assert csv["own"].splitlines()[-1].split(b",")[0] == b"4.192"  # the last good point


def test_threads_where_the_step_cannot_be_made_in_c_are_refused(system, tmp_path):
    out = tmp_path / "x.csv"
    cmd = [*RUN, str(system), "--stop", "0.1", "--threads", "2", "--step-size", "controller=0.005", "-o", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 2 and "needs the native step: multi-rate" in proc.stderr, proc.stderr
    assert not out.exists()


def test_an_unknown_component_cannot_have_its_own_interpreter(system, tmp_path):
    proc = subprocess.run(
        [*RUN, str(system), "--stop", "0.1", "--threads", "2", "--own-interpreter", "plnat", "-o", str(tmp_path / "x")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "no component ['plnat']" in proc.stderr, proc.stderr
    assert not (tmp_path / "x").exists()


def test_threads_change_nothing_where_fmus_share_the_hosts_interpreter(tmp_path, faulty_fmu):
    """Plain pythonfmu FMUs run in the host's interpreter: one lock, so one lane, and it says so."""
    d = faulty_system(tmp_path, faulty_fmu)
    alg = JacobiAlgorithm(threads=2)
    res = simulate(d, algorithm=alg, variables=["bad.y"])
    assert not alg.parallel and "change nothing" in res.lanes
    serial = simulate(d, variables=["bad.y"])
    assert np.array_equal(res.results.data, serial.results.data)


def test_an_fmu_asked_for_its_own_interpreter_gets_one(system, tmp_path):
    """With FTQ_FMU_OWN_INTERPRETER=1 in a Python host, each self-contained FMU starts the interpreter
    it carries in a link namespace of its own and says which (``ftq_fmu_interpreter``)."""
    code = f"""
import ctypes, sys, zipfile
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
zf = zipfile.ZipFile({str(system)!r}); names = [n for n in zf.namelist() if n.endswith(".fmu")]
zf.extractall({str(tmp_path)!r})
out = []
for n in names:
    d = extract({str(tmp_path)!r} + "/" + n); md = read_model_description(d)
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName="i")
    s.instantiate()
    q = s.dll.ftq_fmu_interpreter; q.restype = ctypes.c_long
    s.setupExperiment(startTime=0); s.enterInitializationMode(); s.exitInitializationMode()
    for k in range(50):
        s.doStep(k * 1e-3, 1e-3)
    vrs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    out.append((q(), s.getReal(vrs)))
print(repr(out))
"""
    results = {}
    for own in ("1", "0"):
        env = {**os.environ, "FTQ_FMU_OWN_INTERPRETER": own}
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
        assert proc.returncode == 0, proc.stderr
        results[own] = eval(proc.stdout.strip().splitlines()[-1])  # noqa: S307 - our own output
    spaces = [ns for ns, _ in results["1"]]
    assert len(set(spaces)) == len(spaces) and min(spaces) > 0  # one namespace each
    assert [ns for ns, _ in results["0"]] == [0] * len(spaces)  # the host's interpreter
    assert [v for _, v in results["1"]] == [v for _, v in results["0"]]  # the same numbers


def test_when_link_namespaces_run_out_the_fmus_run_in_the_hosts_interpreter(system):
    """glibc's link namespaces are not given back (an interpreter cannot be unloaded): a process
    that keeps asking runs out of them.  The FMUs then start in the host's interpreter, the run goes
    on with the same results and says why."""
    code = f"""
import numpy as np, ftq_fmu
from sspmaster.algorithm import JacobiAlgorithm
serial = ftq_fmu.run({str(system)!r}, build=False, stop=0.05, variables="all")
names = ["reference", "plant", "differentiator", "controller"]
for attempt in range(8):
    alg = JacobiAlgorithm(threads=2, isolate=names)
    res = ftq_fmu.run({str(system)!r}, build=False, stop=0.05, variables="all", algorithm=alg)
    assert np.array_equal(res.results.data, serial.results.data)
    if isinstance(res.lanes, str):
        print(attempt, res.lanes)
        break
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    attempt, _, why = proc.stdout.strip().splitlines()[-1].partition(" ")
    assert 1 <= int(attempt) <= 4, proc.stdout  # 4 namespaces a run: glibc has room for 10 to 15
    assert "change nothing here" in why and "no interpreter of its own" in why, why
    assert "namespace" in why or "static TLS" in why, why


def test_threads_need_the_jacobi_algorithm_and_a_whole_number():
    from sspmaster.algorithm import make_algorithm

    with pytest.raises(OptionError, match="Jacobi"):
        make_algorithm("gauss-seidel", threads=2)
    with pytest.raises(OptionError, match="whole number"):
        JacobiAlgorithm(threads=0)


def test_the_stepper_library_is_compiled_once(tmp_path):
    from sspmaster.cache import cached_library
    from sspmaster.stepper import HERE

    source = HERE / "native" / "stepper.c"
    first = cached_library(source, tmp_path, flags=("-pthread",))
    assert first is not None and first.is_file() and first.parent == tmp_path
    mtime = first.stat().st_mtime_ns
    assert cached_library(source, tmp_path, flags=("-pthread",)) == first
    assert first.stat().st_mtime_ns == mtime
    lib = ctypes.CDLL(str(first))
    assert lib.sm_run and lib.sm_team_new


def test_the_choice_of_interpreters_of_their_own():
    from sspmaster.stepper import OWN_LIMIT, choose_isolated, isolation_cost, predicted_step

    two = {"a": 1.0, "b": 1.0}
    assert len(choose_isolated(two, set(two), 2)) == 1  # one moves: max(1, 1.06) beats 2 and 1.24 for both
    assert choose_isolated(two, set(two), 1) == set() and choose_isolated(two, set(), 2) == set()
    assert choose_isolated({"a": 1.0, "b": 0.1}, {"b"}, 2) == {"b"}  # only b can move
    # moving the big one would cost it 1.06 x 10 > 10.5 (both together): the small one moves
    uneven = {"big": 10.0, "small": 0.5}
    assert isolation_cost(1) * 10.0 > 10.5 and choose_isolated(uneven, set(uneven), 2) == {"small"}
    # more interpreters cost more each: of 8 equal FMUs 3 move (max(5, 3 x 1.54)), not 4 (4 x 1.96)
    eight = {f"c{i}": 1.0 for i in range(8)}
    assert len(choose_isolated(eight, set(eight), 2)) == 3
    # more than 12: the costliest first, each one that makes the step shorter, at most OWN_LIMIT: 16, 15
    # and 14 (max(91, 45 x 1.54)); 13 would make it max(78, 58 x 1.96), and so would 12 down to 2; 1 fits
    many = {f"c{i}": float(i + 1) for i in range(16)}
    greedy = choose_isolated(many, set(many), 2)
    assert greedy == {"c15", "c14", "c13", "c0"} and len(greedy) <= OWN_LIMIT
    assert predicted_step(many, greedy, 2) < predicted_step(many, set(), 2)


def test_the_interpreters_of_their_own_are_decided_once_from_the_step_costs(tmp_path):
    """``decide_isolated``, before the FMUs are instantiated: from the host's step costs where they
    cover every FMU (the project's, ``fmu.catalog.STEP_COSTS``: the reference and the controller,
    the fastest fixed choice measured on system.ssp), else every FMU that can have one, at most
    ``OWN_LIMIT`` in the system's order; none on one thread or where no FMU can have one."""
    from types import SimpleNamespace

    from ftq_fmu.fmu.catalog import STEP_COSTS
    from sspmaster.interpreters import protocol_for
    from sspmaster.stepper import BY_STEP_COSTS, OWN_LIMIT, decide_isolated

    def sims(identifiers, able=True):
        out = {}
        for name, identifier in identifiers.items():
            folder = tmp_path / name
            (folder / "binaries" / "linux64").mkdir(parents=True, exist_ok=True)
            if able:
                (folder / "binaries" / "linux64" / "libftq_namespace.so").touch()
            md = SimpleNamespace(coSimulation=SimpleNamespace(modelIdentifier=identifier))
            out[name] = SimpleNamespace(name=name, unzip_dir=str(folder), md=md, protocol=protocol_for(folder))
        return out

    system = {"reference": "FtqReference", "plant": "FtqPlant", "differentiator": "FtqDifferentiator"}
    system["controller"] = "FtqController"
    assert decide_isolated(sims(system), 2, STEP_COSTS) == ({"reference", "controller"}, BY_STEP_COSTS)
    pid = {"reference": "FtqReference", "plant": "FtqPlant", "controller": "FtqPid"}
    assert decide_isolated(sims(pid), 2, STEP_COSTS) == ({"plant"}, BY_STEP_COSTS)  # max(32 x 1.06, 35) us
    other = {**system, "extra": "Other"}  # a cost unknown: every FMU that can
    assert decide_isolated(sims(other), 2, STEP_COSTS)[0] == set(other)
    many = {f"c{k}": "Other" for k in range(12)}
    assert decide_isolated(sims(many), 2, None)[0] == {f"c{k}" for k in range(OWN_LIMIT)}
    assert decide_isolated(sims(system), 1, STEP_COSTS)[0] == set()
    assert decide_isolated(sims({"a": "A"}, able=False), 2, None)[0] == set()


def test_the_worker_threads_are_kept_for_the_next_run(system):
    """Worker threads that have called other interpreters never exit (their thread-specific memory
    there is another libc's): a second run on threads takes the first run's idle team."""
    code = f"""
import os, ftq_fmu
from sspmaster.algorithm import JacobiAlgorithm
counts = []
for _ in range(3):
    alg = JacobiAlgorithm(threads=2, isolate=["differentiator"])
    ftq_fmu.run({str(system)!r}, build=False, stop=0.05, algorithm=alg)
    assert alg.parallel
    counts.append(len(os.listdir("/proc/self/task")))
print(counts)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    counts = eval(proc.stdout.strip().splitlines()[-1])  # noqa: S307 - our own output
    assert counts[0] == counts[1] == counts[2], counts


def test_the_lanes_move_only_where_that_pays_more_than_a_noisy_window():
    """``_place`` with ``SETTLE``: the plant and the differentiator share the host's lock (lane 0); the
    controller and the reference have locks of their own.  A window in which the controller seems
    slower moves nothing unless moving cuts the busiest lane's work by more than SETTLE."""
    from types import SimpleNamespace

    from sspmaster.stepper import SETTLE, NativeStepper

    units = [SimpleNamespace(lane=0) for _ in range(4)]
    names = ["plant", "differentiator", "controller", "reference"]
    fake = SimpleNamespace(locks=[0, 0, 1, 2], lanes=2, units=units, sims=[SimpleNamespace(name=n) for n in names], n=4)

    def lanes():
        return [u.lane for u in units]

    NativeStepper._place(fake, {0: 28, 1: 37, 2: 40, 3: 12})
    assert lanes() == [0, 0, 1, 1]  # 65 on lane 0, 52 on lane 1
    NativeStepper._place(fake, {0: 28, 1: 37, 2: 70, 3: 12}, SETTLE)  # moving: 82 -> 77, under 10 %
    assert lanes() == [0, 0, 1, 1]
    NativeStepper._place(fake, {0: 28, 1: 37, 2: 90, 3: 12}, SETTLE)  # moving: 102 -> 90, over 10 %
    assert lanes() == [0, 0, 1, 0] and fake.placement["reference"] == 0
    NativeStepper._place(fake, {0: 28, 1: 37, 2: 40, 3: 12})  # without SETTLE: the best, however small the gain
    assert lanes() == [0, 0, 1, 1]
