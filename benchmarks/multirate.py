"""Measured in one run: the master's stepping against a baseline master, multi-rate stepping, and
checkpoints.

1. **No regression**: the stepping of ``system.ssp`` (40 s at 1 ms, initialisation excluded) by this
   master and by the master of ``--baseline`` (a git revision, checked out into a temporary
   worktree), on the same archive, alternating (target: within 3 %).
2. **Multi-rate**: the same stepping with the FL controller at 5 ms (``step_sizes``).
3. **Checkpoints**: the cost of one checkpoint of ``system.ssp`` (every FMU's state serialized, the
   stores, JSON, written atomically), its size, and the largest difference between a resumed run
   and the uninterrupted one (expected 0).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from performance import baseline_tree  # noqa: E402

#: run in a child (this master or the baseline's, by PYTHONPATH): the best stepping time of 40 s
STEPPING = """
import sys, time
try:  # a baseline whose master lived in the project (PYTHONPATH puts its src/ first; the editable
    # install's path, later, holds sspmaster, which such a baseline does not have)
    from ftq_fmu.cosim.execution import Execution
    from ftq_fmu.cosim.run import open_model
except ImportError:  # the master as its own package
    from sspmaster.execution import Execution
    from sspmaster.run import open_model
archive, stop, sizes = sys.argv[1], float(sys.argv[2]), eval(sys.argv[3])
kw = {"step_sizes": sizes} if sizes else {}
with open_model(archive) as system:
    ex = Execution(system, stop=stop, **kw)
    ex.initialize()
    t0 = time.perf_counter()
    if hasattr(ex.algorithm, "do_step"):  # this master: the algorithm owns its simulators
        for k in range(ex.n_steps):
            ex.algorithm.do_step(ex.t0 + k * ex.h)
    else:  # the baseline's: the algorithm calls back into the execution
        for k in range(ex.n_steps):
            ex.algorithm.step(ex, k, ex.t0 + k * ex.h, ex.h)
    print(time.perf_counter() - t0)
    ex.close()
"""


def stepping(src: Path, archive: Path, stop: float, sizes: dict | None = None) -> float:
    env = {**os.environ, "PYTHONPATH": str(src)}
    cmd = [sys.executable, "-c", STEPPING, str(archive), str(stop), repr(sizes or {})]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True).stdout
    return float(out.split()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="3ed95d1", help="git revision of the baseline master ('' for none)")
    ap.add_argument("--stop", type=float, default=40.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    import ftq_fmu
    from ftq_fmu.systems import build_system

    archive = build_system("system")
    with baseline_tree(a.baseline) if a.baseline else contextlib.nullcontext() as base:
        ours, theirs, multi = [], [], []
        for i in range(a.repeat):  # alternating, each master first in every other round: the machine is noisy
            pair = [(ours, ROOT), (theirs, base)] if base is not None else [(ours, ROOT)]
            for found, tree in pair if i % 2 == 0 else pair[::-1]:
                found.append(stepping(tree / "src", archive, a.stop))
            multi.append(stepping(ROOT / "src", archive, a.stop, {"controller": 5e-3}))
    n = round(a.stop / 1e-3)
    o, m = min(ours), min(multi)
    if theirs:
        t = min(theirs)
        print(
            f"1. stepping of system.ssp ({n} steps): this master {o:.2f} s ({o / n * 1e6:.1f} us/step), "
            f"baseline {a.baseline} {t:.2f} s, ratio {o / t:.3f} (target <= 1.03)"
        )
    else:
        print(f"1. stepping of system.ssp ({n} steps): this master {o:.2f} s ({o / n * 1e6:.1f} us/step), no baseline")
    print(f"2. multi-rate, the controller at 5 ms: {m:.2f} s ({m / o:.2f}x the single-rate stepping)")

    from sspmaster.checkpoint import capture
    from sspmaster.execution import Execution
    from sspmaster.run import open_model

    with tempfile.TemporaryDirectory(prefix="ftq_ckpt_") as tmp:
        tmp = Path(tmp)
        with open_model(archive) as system:
            ex = Execution(system, stop=1.0, checkpoint=(tmp / "x.ckpt", 0.5))
            ex.initialize()
            for k in range(100):
                ex.algorithm.do_step(ex.t0 + k * ex.h)
            costs = []
            for _ in range(50):
                t0 = time.perf_counter()
                ex.write_checkpoint(100, ex.t0 + 100 * ex.h)
                costs.append(time.perf_counter() - t0)
            capture_cost = min(_timed(lambda: capture(ex, 100, 0.1)) for _ in range(20))
            size = (tmp / "x.ckpt").stat().st_size
            ex.close()
        full, part, ck = tmp / "full.csv", tmp / "part.csv", tmp / "run.ckpt"
        ftq_fmu.run(archive, stop=5.0, output=full, checkpoint=(ck, 2.0), build=False, keep_results=False)
        lines = full.read_text().splitlines(keepends=True)
        part.write_text("".join(lines[:4500]))
        ftq_fmu.run(archive, stop=5.0, output=part, resume=ck, build=False, keep_results=False)
        same = part.read_bytes() == full.read_bytes()
    print(
        f"3. one checkpoint of system.ssp: {min(costs) * 1e3:.2f} ms written (median "
        f"{sorted(costs)[len(costs) // 2] * 1e3:.2f} ms; capturing the state alone {capture_cost * 1e3:.2f} ms), "
        f"{size / 1e3:.1f} kB; resumed run's CSV {'identical to' if same else 'DIFFERENT from'} the uninterrupted run's"
    )


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
