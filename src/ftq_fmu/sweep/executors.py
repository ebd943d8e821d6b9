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
import os
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from sspmaster.errors import OptionError
from sspmaster.outputs import OutputFile

from .runner import MODEL_KEY, TIMESERIES_KEY, model_bytes, run_case, run_shipped_case
from .study import GENERIC, Study


def run_serial(spec: dict, cases, out_dir: str | None, study: Study = GENERIC) -> Iterator[dict]:
    for case in cases:
        yield run_case(spec, case.id, case.params, out_dir, study)


def run_processes(spec: dict, cases, out_dir: str | None, workers: int, study: Study = GENERIC) -> Iterator[dict]:
    """A local pool of ``workers`` processes.  The workers ignore SIGINT (the sweep decides) and die
    with the sweep: on an interrupt or any error they are killed here, and if the sweep's process is
    killed outright (SIGKILL), each notices within a second that its parent is gone and exits.

    A worker that dies (killed, out of memory, a crash in native code) costs only its case: the
    cases the broken pool had not finished run again in a new pool, and a case in flight at a second
    break runs alone, in a pool of its own; a case that breaks its own pool is recorded as failed with
    the cause.  The workers' temporary folders live in one folder of the sweep's, removed at the end,
    so a killed worker leaves nothing behind."""
    import shutil
    import tempfile

    scratch = tempfile.mkdtemp(prefix="ftq_sweep_workers_")
    strikes: dict[str, int] = {}
    pending = list(cases)
    try:
        while pending:
            alone = [c for c in pending if strikes.get(c.id, 0) >= 2]
            together = [c for c in pending if strikes.get(c.id, 0) < 2]
            pending = []
            batches = ([together] if together else []) + [[c] for c in alone]
            for batch in batches:
                broken = yield from _pool_round(spec, batch, out_dir, 1 if len(batch) == 1 else workers, study, scratch)
                for case, cause in broken:
                    if len(batch) == 1 and strikes.get(case.id, 0) >= 2:  # it broke a pool of its own
                        yield _died(case, study, cause)
                    else:
                        strikes[case.id] = strikes.get(case.id, 0) + 1
                        pending.append(case)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _pool_round(spec, batch, out_dir, workers, study, scratch):
    """Run ``batch`` in one pool, yielding each finished row; return [(case, cause)] of the cases lost
    to a broken pool (a worker died)."""
    from concurrent.futures.process import BrokenProcessPool

    # spawn: a clean interpreter per worker, never a fork of a process that has FMUs loaded
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("spawn"),
        initializer=worker_init,
        initargs=(os.getpid(), scratch),
    )
    finished = False
    lost = []
    try:
        futures = {pool.submit(run_case, spec, c.id, c.params, out_dir, study): c for c in batch}
        for f in as_completed(futures):
            try:
                row = f.result()
            except BrokenProcessPool as exc:
                lost.append((futures[f], _cause(pool, exc)))
                continue
            yield row
        finished = True
    finally:
        if not finished:
            stop_pool(pool)
        pool.shutdown(wait=True, cancel_futures=True)
    return lost


def _cause(pool, exc) -> str:
    codes = sorted({p.exitcode for p in (getattr(pool, "_processes", None) or {}).values() if p.exitcode})
    died = ", ".join(f"signal {-c}" if c < 0 else f"exit code {c}" for c in codes)
    return f"the worker process running it died ({died or exc})"


def _died(case, study: Study, cause: str) -> dict:
    return {"case": case.id, **case.params, **study.failed, "status": "failed", "error": cause, "wall_s": 0.0}


def stop_pool(pool: ProcessPoolExecutor) -> None:
    """Kill a pool's workers now (their running cases are lost, as on a crash; nothing is stored)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.kill()
    for proc in procs:
        proc.join(5)


def worker_init(parent: int, scratch: str | None = None) -> None:
    """In each pool worker: ignore SIGINT, exit when the sweep process ``parent`` is gone, and keep
    temporary folders under the sweep's ``scratch`` folder."""
    import signal
    import tempfile
    import threading
    import time

    if scratch is not None:
        os.environ["TMPDIR"] = scratch
        tempfile.tempdir = scratch

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:  # Linux: the kernel sends SIGKILL when the parent dies
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass

    def watch() -> None:  # anywhere: poll for the parent (reparented when it dies)
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(0.5)

    if os.getppid() != parent:
        os._exit(1)
    threading.Thread(target=watch, name="ftq-parent-watch", daemon=True).start()


def run_dask(
    spec: dict, cases, out_dir: str | None, workers: int, scheduler: str | None, study: Study = GENERIC
) -> Iterator[dict]:
    try:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
    except ImportError as exc:  # pragma: no cover - the cluster extra
        raise OptionError("the Dask executor needs `pip install 'ftq-fmu[cluster]'` (dask.distributed)") from exc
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
        futures = {
            c.id: client.submit(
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
        }
        by_key = {f.key: c for c, f in zip(cases, futures.values())}
        for f in dask_completed(list(futures.values())):
            try:
                row = f.result()
            except Exception as exc:  # a worker that died on it (Dask's KilledWorker, after its retries)
                if type(exc).__name__ != "KilledWorker":
                    raise
                row = _died(by_key[f.key], study, f"the workers running it died ({exc})")
            text = row.pop(TIMESERIES_KEY, None)
            if text is not None:
                with OutputFile(Path(out_dir) / "cases" / f"{row['case']}.csv", "case time series") as csv:
                    csv.write_text(text)
            yield row
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
