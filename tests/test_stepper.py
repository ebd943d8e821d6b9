"""The master's native Jacobi step (cosim/stepper.py) and stepping on threads.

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
from ftq_fmu.cosim.algorithm import JacobiAlgorithm
from ftq_fmu.cosim.run import simulate
from ftq_fmu.errors import FmuError, OptionError
from ftq_fmu.systems import REPO, build_system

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
    by the choice from measured costs, and by the user's (--own-interpreter)."""
    csv = {}
    runs = {"serial": ["--threads", "1"], "chosen": ["--threads", "2"]}
    runs["asked"] = ["--threads", "2", "--own-interpreter", "differentiator", "--own-interpreter", "reference"]
    for name, extra in runs.items():
        out = tmp_path / f"{name}.csv"
        cmd = [*RUN, str(system), "--variables", "all", "-o", str(out), *extra]  # 40 s: moves pay
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
        csv[name] = out.read_bytes()
        said = f"{proc.stdout}\n{proc.stderr}"
        if name == "serial":
            continue
        own = {"differentiator", "reference"}
        if name == "chosen":
            # the first choice, after 200 steps, always pays here (~1.3 s saved against ~0.2 s to start
            # two interpreters); the run may undo it later where it measures slower (the second core
            # busy for a while), so its end is checked against the choice it says it made last
            moves = [ln for ln in proc.stdout.splitlines() if ln.startswith("interpreters of their own")]
            assert len(moves) == 1 and ": t = 0.2 s: " in moves[0], said
            changes = moves[0].split(" chose: ", 1)[1].split("; ")  # "t = 0.2 s: a, b; t = 4.3 s: c"
            last = changes[-1].split(": ", 1)[1]
            own = set() if last == "none" else set(last.split(", "))
            if not own:
                assert "threads would not pay here" in proc.stderr, said
                continue
        else:
            assert "as the measured step costs chose" not in proc.stdout, said
        line = [ln for ln in proc.stdout.splitlines() if ln.startswith("stepped on")]
        assert len(line) == 1 and line[0].startswith("stepped on 2 threads: ") and "warning" not in proc.stderr, said
        lanes = line[0].split(": ", 1)[1].removesuffix(" (*: an interpreter of its own)").split("; ")
        placed = [c for lane in lanes for c in lane.split(", ")]
        assert sorted(c.rstrip("*") for c in placed) == ["controller", "differentiator", "plant", "reference"]
        assert {c.rstrip("*") for c in placed if c.endswith("*")} == own, said
    assert csv["serial"] == csv["chosen"] == csv["asked"]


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
from ftq_fmu.cosim.algorithm import JacobiAlgorithm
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
    from ftq_fmu.cosim.algorithm import make_algorithm

    with pytest.raises(OptionError, match="Jacobi"):
        make_algorithm("gauss-seidel", threads=2)
    with pytest.raises(OptionError, match="whole number"):
        JacobiAlgorithm(threads=0)


def test_the_stepper_library_is_compiled_once(tmp_path):
    from ftq_fmu.cosim.stepper import HERE
    from ftq_fmu.fmu.native import cached_library

    first = cached_library(HERE / "native" / "ftq_stepper.c", flags=("-pthread",))
    assert first is not None and first.is_file()
    mtime = first.stat().st_mtime_ns
    assert cached_library(HERE / "native" / "ftq_stepper.c", flags=("-pthread",)) == first
    assert first.stat().st_mtime_ns == mtime
    lib = ctypes.CDLL(str(first))
    assert lib.ftq_run and lib.ftq_team_new


def test_the_choice_of_interpreters_of_their_own():
    from ftq_fmu.cosim.stepper import OWN_LIMIT, choose_isolated, isolation_cost, predicted_step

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


def test_the_run_reviews_its_choice():
    """``InterpreterChoice``: the first choice after the warm-up, a choice measured slower than one
    tried before is undone, costs whose shares have changed make the choice again, and the steps
    just after a move (new interpreters warming up) are not measured."""
    from ftq_fmu.cosim.stepper import CALIBRATION_STEPS, REVIEW_STEPS, WARMUP_STEPS, InterpreterChoice

    free = lambda own: 0.0  # noqa: E731
    hold = {"ref": 10e-6, "plant": 23e-6, "diff": 33e-6, "ctrl": 15e-6}  # the controller in its hover hold
    after = {**hold, "ctrl": 34e-6}

    def reviews(c, windows, to_start=free):
        """[(step, choice or None)] of the reviews with these (costs, wall per step) windows; a
        settling review (after the start or a move) measures nothing and is given 1 s a step."""
        k, out, own = c.next_review(0), [], set()
        for costs, wall in windows:
            while c.settling:
                assert c.review(k, own, costs, 1.0, to_start) is None
                k = c.next_review(k)
            out.append((k, c.review(k, own, costs, wall, to_start)))
            own = own if out[-1][1] is None else out[-1][1]  # the move the run makes
            k = c.next_review(k)
        return out

    c = InterpreterChoice(set(hold), 2, 40_000)
    assert c.next_review(0) == WARMUP_STEPS and c.next_review(WARMUP_STEPS) == CALIBRATION_STEPS
    slow = {n: 2 * v for n, v in hold.items()}  # the machine slows down: every FMU alike
    windows = [(hold, 81e-6), (hold, 50e-6), (hold, 52e-6), (hold, 70e-6), (slow, 100e-6), (slow, 100e-6)]
    windows += [(after, 80e-6), (after, 80e-6), (after, 60e-6)]
    got = reviews(c, windows)
    assert got[0] == (CALIBRATION_STEPS, {"plant", "ctrl"})  # max(43, 38 x 1.24) against 81
    after_move = CALIBRATION_STEPS + WARMUP_STEPS  # the settling window after the move
    assert got[1] == (after_move + REVIEW_STEPS, None) and got[2][1] is None  # measured as predicted
    assert [own for _, own in got[3:6]] == [None] * 3  # slower, but the costs' shares are the same
    assert got[6][1] is None  # the controller's share 19 % -> 34 % ...
    again = got[7][1]  # ... twice: the costs changed, the choice is made again
    assert again == {"ctrl", "ref"}  # max(56, 44 x 1.24) against max(43, 57 x 1.24)
    assert got[8][1] is None
    # a choice that measures slower than the one before it (twice) is undone (its instances were kept)
    c = InterpreterChoice(set(hold), 2, 40_000)
    got = reviews(c, [(hold, 81e-6), (hold, 95e-6), (hold, 95e-6), (hold, 80e-6), (hold, 80e-6)])
    assert [own for _, own in got] == [{"plant", "ctrl"}, None, set(), None, None]  # and it is not tried again
    assert c.next_review(2200) == 2200 + REVIEW_STEPS and c.next_review(39_500) == -1
    # a run resumed from a checkpoint at step 5000 settles and measures from there
    c = InterpreterChoice(set(hold), 2, 40_000)
    k = c.next_review(5000)
    assert k == 5000 + WARMUP_STEPS and c.review(k, set(), hold, 1.0, free) is None and c.costs == {}
    assert c.next_review(k) == 5000 + CALIBRATION_STEPS
    assert c.review(5200, set(), hold, 81e-6, free) == {"plant", "ctrl"} and c.costs == hold  # measured
    # a move must pay back twice what starting its interpreters costs over the steps left
    c = InterpreterChoice(set(hold), 2, 1000)
    assert reviews(c, [(hold, 81e-6)], lambda own: 0.02) == [(CALIBRATION_STEPS, None)]  # 800 x 34 us < 0.04 s


def test_moves_between_interpreters_during_a_run_keep_the_results(system):
    """The choice of interpreters changes during a run (``Execution.move``): FMUs move into
    interpreters of their own, back into the host's (into the instance they left), and into one
    they had before; every moved FMU steps under the lock it was moved to, and the recorded
    outputs are the serial run's, bit for bit."""
    code = f"""
import numpy as np, ftq_fmu
from ftq_fmu.cosim.algorithm import JacobiAlgorithm
PLAN = {{200: {{"differentiator", "reference"}}, 400: {{"controller"}}, 600: {{"differentiator"}}, 800: set()}}

class Planned(JacobiAlgorithm):
    seen = []

    def review(self, k, to_start, per_step):
        super().review(k, to_start, per_step)
        self.review_at = min((s for s in PLAN if s > k), default=-1)
        if k not in PLAN:  # the warm-up's end
            return None
        locks = dict(zip([s.name for s in self.native.sims], self.native.locks))
        self.seen.append((k, sorted(n for n, lock in locks.items() if lock), to_start(PLAN[k])))
        return PLAN[k]

serial = ftq_fmu.run({str(system)!r}, build=False, stop=1.0, variables="all")
alg = Planned(threads=2)
res = ftq_fmu.run({str(system)!r}, build=False, stop=1.0, variables="all", algorithm=alg)
assert np.array_equal(res.results.data, serial.results.data)
print(([(k, own, round(cost, 3) > 0) for k, own, cost in alg.seen], alg.moves, res.own_interpreters))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    seen, moves, own = eval(proc.stdout.strip().splitlines()[-1])  # noqa: S307 - our own output
    assert seen == [
        (200, [], True),  # two interpreters to start
        (400, ["differentiator", "reference"], True),  # the controller's is new
        (600, ["controller"], False),  # the differentiator's is set aside: no cost
        (800, ["differentiator"], False),  # back to the host's: no interpreter to start
    ]
    assert moves == [(0.2, ["differentiator", "reference"]), (0.4, ["controller"]), (0.6, ["differentiator"])] + [
        (0.8, [])
    ]
    assert own is None


def test_a_move_is_made_where_it_pays():
    from ftq_fmu.cosim.stepper import predicted_step, worth_moving

    costs = {"a": 10e-6, "b": 30e-6, "c": 30e-6, "d": 30e-6}
    free = lambda own: 0.0  # noqa: E731
    best = worth_moving(costs, set(costs), set(), 2, 40_000, free)
    assert best is not None and predicted_step(costs, best, 2) < 0.9 * predicted_step(costs, set(), 2)
    assert worth_moving(costs, set(costs), best, 2, 40_000, free) is None  # the best already
    # the saving over the steps left is 2 x what starting the interpreters costs, or no move
    saved = (predicted_step(costs, set(), 2) - predicted_step(costs, best, 2)) * 1000
    assert worth_moving(costs, set(costs), set(), 2, 1000, lambda own: saved / 2 * 1.01) is None
    assert worth_moving(costs, set(costs), set(), 2, 1000, lambda own: saved / 2 * 0.99) == best
    # a change that predicts less than MOVE_GAIN is not made, however long the run
    near = {"a": 30e-6, "b": 30e-6}
    assert worth_moving(near, {"a"}, set(), 2, 10**9, free) == {"a"}  # max(30, 31.8) against 60
    assert worth_moving({"a": 30e-6, "b": 33e-6}, {"a", "b"}, {"a"}, 2, 10**9, free) is None
    assert worth_moving(costs, set(costs), set(), 1, 10**9, free) is None  # one thread: no move


def test_the_worker_threads_are_kept_for_the_next_run(system):
    """Worker threads that have called other interpreters never exit (their thread-specific memory
    there is another libc's): a second run on threads takes the first run's idle team."""
    code = f"""
import os, ftq_fmu
from ftq_fmu.cosim.algorithm import JacobiAlgorithm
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
