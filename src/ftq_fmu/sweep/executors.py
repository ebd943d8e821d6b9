"""Executors: in-process serial, a local process pool (default), dask.distributed.

pythonfmu FMUs run Python under the GIL inside the host process, so threads cannot run cases in
parallel; processes can (``benchmarks/sweep.py`` measures it).  Every executor yields finished
rows in completion order; the caller stores each one as it arrives.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed

from .runner import run_case


def run_serial(spec: dict, cases, out_dir: str | None) -> Iterator[dict]:
    for case in cases:
        yield run_case(spec, case.id, case.params, out_dir)


def run_processes(spec: dict, cases, out_dir: str | None, workers: int) -> Iterator[dict]:
    # spawn: a clean interpreter per worker, never a fork of a process that has FMUs loaded
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(run_case, spec, c.id, c.params, out_dir) for c in cases]
        for f in as_completed(futures):
            yield f.result()


def run_dask(spec: dict, cases, out_dir: str | None, workers: int, scheduler: str | None) -> Iterator[dict]:
    try:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
    except ImportError as exc:  # pragma: no cover - the cluster extra
        raise RuntimeError("the Dask executor needs `pip install -e '.[cluster]'` (dask.distributed)") from exc
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        futures = [client.submit(run_case, spec, c.id, c.params, out_dir, key=f"ftq-{c.id}-{id(spec)}", pure=False)
                   for c in cases]  # fmt: skip
        for f in dask_completed(futures):
            yield f.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
