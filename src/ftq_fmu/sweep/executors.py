"""Executors: in-process serial, a local process pool (default), dask.distributed.

pythonfmu FMUs run Python under the GIL inside the host process, so threads cannot run cases in
parallel; processes can (``benchmarks/sweep.py`` measures it).  Every executor yields finished
rows in completion order; the caller stores each one as it arrives.

On Dask the workers may be other machines with no shared file system, so nothing is read from the
client's disk there: the base model (an .ssp, an SSP folder zipped in memory, or an .fmu) is sent
once to every worker as bytes, named by its SHA-256, and written and extracted once per worker
(``runner.shipped_model``); each case's time series comes back inside its row and is written into
the client's store.  A worker machine needs the package installed, nothing else.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from .runner import MODEL_KEY, TIMESERIES_KEY, model_bytes, run_case, run_shipped_case
from .study import GENERIC, Study


def run_serial(spec: dict, cases, out_dir: str | None, study: Study = GENERIC) -> Iterator[dict]:
    for case in cases:
        yield run_case(spec, case.id, case.params, out_dir, study)


def run_processes(spec: dict, cases, out_dir: str | None, workers: int, study: Study = GENERIC) -> Iterator[dict]:
    # spawn: a clean interpreter per worker, never a fork of a process that has FMUs loaded
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(run_case, spec, c.id, c.params, out_dir, study) for c in cases]
        for f in as_completed(futures):
            yield f.result()


def run_dask(
    spec: dict, cases, out_dir: str | None, workers: int, scheduler: str | None, study: Study = GENERIC
) -> Iterator[dict]:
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
        blob, digest = model_bytes(spec["base_path"])
        shipped = client.scatter(blob, broadcast=True, hash=False)
        remote = {k: v for k, v in spec.items() if k != "base_path"} | {MODEL_KEY: digest}
        keep = bool(out_dir and spec.get("timeseries"))
        futures = [
            client.submit(
                run_shipped_case,
                remote,
                c.id,
                c.params,
                shipped,
                keep,
                study,
                pure=False,
                key=f"ftq-{digest[:12]}-{c.id}-{id(spec)}",
            )
            for c in cases
        ]
        for f in dask_completed(futures):
            row = f.result()
            text = row.pop(TIMESERIES_KEY, None)
            if text is not None:
                path = Path(out_dir) / "cases" / f"{row['case']}.csv"
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(text)
            yield row
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
