"""Throughput of ``sweeps/noise_mc.toml`` (16 cases of 15 s) on 2 local processes and on 2 Dask
workers, in cases per minute, and the Dask scheduler's overhead per case.

The overhead is measured with cases that do almost nothing (0.002 s of the true-state system): the
wall time per case minus the case's own time, with 2 workers.  With cases that take C seconds and
an overhead of O seconds per case, the scheduler is the limit beyond about C / O workers.
Run it from the checkout of the code to measure (``PYTHONPATH=<checkout>/src`` for another one).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ftq_fmu.studies import load_spec, run_sweep
from ftq_fmu.sweep.spec import SweepSpec
from ftq_fmu.systems import REPO


def timed_sweep(spec, out: Path, executor: str) -> tuple[float, list]:
    t0 = time.perf_counter()
    store = run_sweep(spec, out, executor, workers=2, progress=False)
    return time.perf_counter() - t0, store.rows()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", type=Path, default=REPO / "sweeps" / "noise_mc.toml")
    a = ap.parse_args()
    spec = load_spec(a.spec)
    n = len(spec.cases())
    with tempfile.TemporaryDirectory() as tmp:
        for executor, label in (("process", "2 local processes"), ("dask", "2 Dask workers")):
            wall, rows = timed_sweep(spec, Path(tmp) / executor, executor)
            rows_mc = rows
            ok = sum(r["status"] == "ok" for r in rows)
            print(f"{spec.name}, {label:18s}: {n / wall * 60:6.1f} cases/min ({wall:5.1f} s, {ok}/{n} ok)")
        walls = {}
        for count in (64, 256):  # the slope between the two: no cluster start-up in it
            tiny = SweepSpec(
                base="ssp/system_true.ssp",
                stop=0.002,
                root=str(REPO),
                name=f"tiny{count}",
                parameters={"plant.X0": {"grid": {"start": 0.0, "stop": 1.0, "num": count}}},
            )
            wall, rows = timed_sweep(tiny, Path(tmp) / f"tiny{count}", "dask")
            walls[count] = (wall, sum(float(r["wall_s"]) for r in rows) / 2)
        (w1, c1), (w2, c2) = walls[64], walls[256]
        per = ((w2 - c2) - (w1 - c1)) / (256 - 64)
        case = walls[256][1] * 2 / 256
        c = wall_case(rows_mc)
        print(
            f"Dask scheduling overhead per case (2 workers): {per * 1e3:6.2f} ms; a noise_mc case takes "
            f"{c:5.2f} s, so the scheduler limits this sweep beyond ~{c / per:5.0f} workers "
            f"(tiny case itself: {case * 1e3:5.1f} ms)"
        )


def wall_case(rows) -> float:
    return sum(float(r["wall_s"]) for r in rows) / len(rows)


if __name__ == "__main__":
    main()
