"""Throughput of a 16-case sweep: serial vs 2 local worker processes vs a Dask LocalCluster with 2 workers.

Measured in one run; prints cases per second and the speed-ups (target >= 1.8x with 2 workers on
this 2-core machine).  Threads are not offered: pythonfmu FMUs run Python under the host's GIL.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from ftq_fmu.studies import QUADROTOR, run_sweep
from ftq_fmu.sweep.spec import SweepSpec
from ftq_fmu.systems import REPO


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--stop", type=float, default=4.0, help="simulated seconds per case")
    a = ap.parse_args()
    spec = SweepSpec(
        base="system.ssp",
        stop=a.stop,
        root=str(REPO),
        parameters={
            "plant.X0": {"grid": {"start": 0.0, "stop": 0.3, "num": 4}},
            "differentiator.substeps": {"values": [1, 2, 3, 4]},
        },
    )
    n = len(spec.cases())
    tmp = Path(tempfile.mkdtemp(prefix="ftq_bench_sweep_"))
    try:
        rates = {}
        for label, executor in (("serial", "serial"), ("2 processes", "process"), ("dask 2 workers", "dask")):
            t0 = time.perf_counter()
            store = run_sweep(spec, tmp / executor, executor, workers=2, progress=False)
            wall = time.perf_counter() - t0
            ok = sum(r["status"] == "ok" for r in store.rows())
            rates[label] = n / wall
            print(f"{label:15s}: {wall:7.2f} s for {n} cases ({ok} ok): {rates[label]:.3f} cases/s")
        # threads, for the record: pythonfmu slaves run Python under the GIL, so they serialise
        from concurrent.futures import ThreadPoolExecutor

        from ftq_fmu.sweep.runner import run_case

        sd = {**spec.to_dict(), "base_path": str(QUADROTOR.resolve(spec))}
        t0 = time.perf_counter()
        with ThreadPoolExecutor(max_workers=2) as pool:
            rows = list(pool.map(lambda c: run_case(sd, c.id, c.params, None, QUADROTOR), spec.cases()))
        wall = time.perf_counter() - t0
        rates["2 threads"] = n / wall
        ok = sum(r["status"] == "ok" for r in rows)
        print(f"{'2 threads':15s}: {wall:7.2f} s for {n} cases ({ok} ok): {rates['2 threads']:.3f} cases/s")
        base = rates["serial"]
        for label in ("2 processes", "dask 2 workers", "2 threads"):
            print(f"speed-up {label:15s}: {rates[label] / base:.2f}x (target >= 1.8x)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
