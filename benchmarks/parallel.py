"""Stepping on threads, how cost grows with the number of FMUs, memory.

4. ``system.ssp`` (self-contained FMUs), stepping (initialisation excluded) on one thread against
   two threads: with the master's choice of FMUs in interpreters of their own (decided before the
   run from the project's step costs, ``fmu.catalog.STEP_COSTS``), with every FMU given one, and
   with the best fixed choice of all (every subset tried once, the best measured again); the four
   kinds measured round by round (one run of each per round, the best of ``--repeat`` rounds), so
   that a change of the machine's load hits all alike; and the recorded outputs of a 2 s run on
   two threads against one, bit for bit.  Each of those stepping figures comes from a process of
   its own.  The target's figure is **paired**: one serial and one two-thread execution (the
   master's choice) of the same system in one process, over the whole run (40 s, ``--paired-stop``),
   stepped in alternating chunks of 500 steps
   (in A B B A order), each chunk timed; the ratio of the sums, with the median and quartiles of
   the chunk pairs' ratios.  The two kinds of a pair run within milliseconds of each other, so the
   machine's drift (this VM's speed moves by up to 30 % over minutes) cancels, where the best of
   rounds compares runs seconds apart.  Target: <= 0.65 x the serial stepping, identical results.
5. Stepping time per step for 4, 8 and 16 FMU instances (copies of the plant and the
   differentiator, each differentiator reading its plant), on one thread and on two; and the main
   job's peak memory (``python master/run.py system.ssp --stop S``, the default recording to CSV)
   for 40, 400 and 4000 s (target: flat).

Every figure from one run of this script; ``--repeat`` takes the best of so many runs each.
"""

from __future__ import annotations

import argparse
import itertools
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: one measurement in a fresh process: glibc's link namespaces are not given back (an interpreter
#: cannot be unloaded), so a long-lived process has room for only ~10 FMUs of their own over its life
MEASURE = """
import json, sys
sys.path.insert(0, {here!r})
from split import stepping
best, alg = stepping({path!r}, {stop!r}, {repeat!r}, **{algorithm!r})
print(json.dumps([best, sorted(alg.own), alg.parallel, alg.lanes if isinstance(alg.lanes, str) else None]))
"""


def stepping(path, stop: float, repeat: int = 1, **algorithm) -> tuple[float, list[str], bool, str | None]:
    """(best stepping time per step, the FMUs with interpreters of their own, parallel, why not) of
    ``repeat`` runs, each in a process of its own."""
    import json

    if "isolate" in algorithm:
        algorithm["isolate"] = list(algorithm["isolate"])
    code = MEASURE.format(here=str(HERE), path=str(path), stop=stop, repeat=1, algorithm=algorithm)
    runs = []
    for _ in range(repeat):
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        runs.append(tuple(json.loads(proc.stdout.strip().splitlines()[-1])))
    return min(runs)


#: the paired measurement: one serial and one threaded execution of the same system in one process,
#: stepped in alternate chunks (ABBA), each chunk timed; printed as JSON
PAIRED = """
import json, sys, time
from sspmaster.algorithm import JacobiAlgorithm
from sspmaster.execution import Execution
from sspmaster.run import open_model
from ftq_fmu.fmu.catalog import STEP_COSTS

path, stop, chunk = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
clock = time.perf_counter
with open_model(path) as one, open_model(path) as two:
    serial = Execution(one, stop=stop, algorithm=JacobiAlgorithm())
    threaded = Execution(two, stop=stop, algorithm=JacobiAlgorithm(threads=2, step_costs=STEP_COSTS))
    pair = {"serial": serial, "threaded": threaded}
    for ex in pair.values():
        ex.initialize()
    times = {kind: [] for kind in pair}
    steps = {kind: 0 for kind in pair}
    n = serial.n_steps
    i = 0
    while steps["serial"] < n:
        order = ("serial", "threaded") if i % 4 in (0, 3) else ("threaded", "serial")  # A B B A
        for kind in order:
            ex, k0 = pair[kind], steps[kind]
            k1 = min(n, k0 + chunk)
            do_step, t0, h = ex.algorithm.do_step, ex.t0, ex.h
            start = clock()
            for k in range(k0, k1):
                do_step(t0 + k * h)
            times[kind].append((clock() - start) / (k1 - k0))
            steps[kind] = k1
        i += 1
    lanes = threaded.algorithm.lanes
    own = sorted(threaded.algorithm.own)
    for ex in pair.values():
        ex.close()
print(json.dumps({"times": times, "own": own, "lanes": lanes if isinstance(lanes, dict) else str(lanes)}))
"""


def paired(path, stop: float, chunk: int = 500) -> dict:
    """{"times": {"serial": [...], "threaded": [...]} (s per step of each chunk, in the order run),
    "own": [...], "lanes": ...}: the master's choice on two threads against one thread, stepped in
    alternate chunks of ``chunk`` steps in one process, so that the machine's load, which drifts over
    seconds, is the same for both within a pair."""
    import json

    cmd = [sys.executable, "-c", PAIRED, str(path), str(stop), str(chunk)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def copies_system(n_pairs: int, dest: Path) -> Path:
    """An SSP folder with ``n_pairs`` plants and differentiators, each differentiator on its plant."""
    from ftq_fmu.core.channels import NAMES
    from ftq_fmu.paths import fmu_dir
    from sspmaster.ssp.writer import ComponentSpec, SystemSpec, ssd_document

    folder = dest / f"copies{2 * n_pairs}"
    (folder / "resources").mkdir(parents=True)
    for name in ("FtqPlant.fmu", "FtqDifferentiator.fmu"):
        shutil.copy(fmu_dir() / name, folder / "resources" / name)
    measured = {f"{c}_meas": "Real" for c in NAMES}
    components, connections = [], []
    for i in range(n_pairs):
        components.append(ComponentSpec(f"plant{i}", "FtqPlant.fmu", outputs=measured))
        components.append(ComponentSpec(f"differentiator{i}", "FtqDifferentiator.fmu", inputs=measured))
        connections += [(f"plant{i}", c, f"differentiator{i}", c) for c in measured]
    spec = SystemSpec(f"copies{2 * n_pairs}", components, connections, stop_time=40.0, step_size=1e-3)
    (folder / "SystemStructure.ssd").write_bytes(ssd_document(spec))
    return folder


#: runs a command and prints its peak RSS (kB): the command is forked from this small process, not
#: from the benchmark (a child's peak counts the parent's pages it shares between fork and exec)
LAUNCH = (
    "import os, subprocess, sys; p = subprocess.Popen(sys.argv[1:]); _, status, usage = os.wait4(p.pid, 0); "
    "print(usage.ru_maxrss); sys.exit(os.waitstatus_to_exitcode(status))"
)


def peak_memory(ssp: Path, stop: float, out: Path) -> tuple[float, float]:
    """(peak RSS in MB of the main job's process, or of its CSV writer if larger; wall time in s) of
    ``python master/run.py ssp --stop stop``."""
    from ftq_fmu.systems import REPO

    t0 = time.perf_counter()
    cmd = [sys.executable, str(REPO / "master" / "run.py"), str(ssp), "--stop", str(stop), "-q", "-o", str(out)]
    proc = subprocess.run([sys.executable, "-c", LAUNCH, *cmd], capture_output=True, text=True, check=True)
    return int(proc.stdout.split()[-1]) / 1024, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stop", type=float, default=40.0, help="simulated time of each stepping, s (system.ssp: 40)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument(
        "--paired-stop", type=float, default=40.0, help="simulated time of the paired measurement, s (the whole run)"
    )
    ap.add_argument("--memory", default="40,400,4000", help="stop times of the memory runs, s ('' for none)")
    a = ap.parse_args()
    import numpy as np

    import ftq_fmu
    from ftq_fmu.systems import build_system
    from sspmaster.algorithm import JacobiAlgorithm

    ssp = build_system("system")
    us = 1e6
    print(f"4. system.ssp stepping, {a.stop:g} s at 1 ms, best of {a.repeat}, us per step:")
    from ftq_fmu.fmu.catalog import STEP_COSTS

    names = ["reference", "plant", "differentiator", "controller"]
    trial = {}
    for k in range(1, len(names) + 1):
        for subset in itertools.combinations(names, k):
            trial[subset] = stepping(ssp, a.stop, 1, threads=2, isolate=subset)[0]
    best_set = min(trial, key=trial.get)
    kinds = {
        "serial": {},
        "chosen": {"threads": 2, "step_costs": STEP_COSTS},
        "every": {"threads": 2, "isolate": names},
        "best": {"threads": 2, "isolate": best_set},
    }
    runs: dict[str, list] = {kind: [] for kind in kinds}
    for _ in range(a.repeat):  # round by round: a change of the machine's load hits every kind alike
        for kind, algorithm in kinds.items():
            runs[kind].append(stepping(ssp, a.stop, 1, **algorithm))
    serial, (chosen, own, *_), every, best = (
        min(runs[kind])[0] if kind != "chosen" else min(runs[kind]) for kind in kinds
    )
    print(f"   one thread                               {serial * us:7.1f}")
    print(f"   two threads, the master's choice         {chosen * us:7.1f}  x{chosen / serial:4.2f}  own: {own}")
    print(f"   two threads, every FMU its own           {every * us:7.1f}  x{every / serial:4.2f}")
    print(f"   two threads, the best of all choices     {best * us:7.1f}  x{best / serial:4.2f}  own: {list(best_set)}")
    pr = paired(ssp, a.paired_stop)
    ts, tt = np.array(pr["times"]["serial"]), np.array(pr["times"]["threaded"])
    ratio, (q1, med, q3) = tt.sum() / ts.sum(), np.percentile(tt / ts, [25, 50, 75])
    print(
        f"   paired, one process, {a.paired_stop:g} s ({len(ts)} chunks of 500 steps each, alternating): one thread "
        f"{ts.mean() * us:6.1f}, "
        f"the master's choice {tt.mean() * us:6.1f}  x{ratio:4.2f} (chunk pairs: median x{med:4.2f}, "
        f"quartiles x{q1:4.2f}-x{q3:4.2f}), own: {pr['own']}"
    )
    print(f"   target <= 0.65 x one thread: the master's choice {'meets' if ratio <= 0.65 else 'misses'} it (paired)")
    one = ftq_fmu.run(ssp, stop=2.0, variables="all", keep_results=True)
    two = ftq_fmu.run(ssp, stop=2.0, variables="all", algorithm=JacobiAlgorithm(threads=2, step_costs=STEP_COSTS))
    same = one.results.columns == two.results.columns and np.array_equal(one.results.data, two.results.data)
    print(f"   2 s, every output, two threads vs one: {'bit-identical' if same else 'DIFFERENT'}")

    print(f"5. stepping per step with N FMU instances (plant + differentiator copies), {a.stop:g} s:")
    with tempfile.TemporaryDirectory() as tmp:
        for n in (4, 8, 16):
            folder = copies_system(n // 2, Path(tmp))
            one_t = stepping(folder, a.stop, a.repeat)[0]
            two_t, own, parallel, why = stepping(folder, a.stop, a.repeat, threads=2, step_costs=STEP_COSTS)
            print(
                f"   N = {n:2d}: one thread {one_t * us:7.1f} us ({one_t * us / n:5.1f} per FMU), two threads "
                f"{two_t * us:7.1f} us (x{two_t / one_t:4.2f}, {len(own)} with interpreters of their own, "
                f"{'parallel' if parallel else 'serial: ' + str(why)})"
            )
    if a.memory:
        print("   the main job's peak memory (default recording to CSV):")
        with tempfile.TemporaryDirectory() as tmp:
            for stop in (float(s) for s in a.memory.split(",")):
                out = Path(tmp) / "run.csv"
                peak, wall = peak_memory(ssp, stop, out)
                size = out.stat().st_size / 1e6
                out.unlink()
                print(f"   {stop:6g} s: peak RSS {peak:6.1f} MB, CSV {size:8.1f} MB, {wall:6.1f} s wall")


if __name__ == "__main__":
    main()
