"""Running the experiments in worker processes of their own (a failing FMU cannot disturb the others).

The runs go to ``workers`` long-lived spawned worker processes, longest first (``expected_cost``), so
that start-up (a process, its imports, the FMUs' first load) is paid once per worker, not once per
run, and the last run to end is a short one.  What isolates a run:

- the FMUs run in a worker, never in the process that draws the figures;
- each run instantiates, and frees, FMUs of its own (of one run, only the files extracted from its
  archive are used again by the next in its worker: ``unpacked``);
- a run whose FMU fails (``FmuError``, caught in the worker) ends with its partial results, and its
  worker is retired: the next run gets a fresh process;
- a worker that dies (a crash in native code, killed, out of memory) costs only the run it was
  running: that run is retried once in a fresh worker, and a run whose worker dies twice is an error
  (``FtqError``); the other runs are not touched.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from ..errors import FtqError
from ..metrics import run_metrics
from ..sweep.executors import worker_init
from .registry import Run

#: the communication step [s] a run without one of its own is costed at (the SSDs' 1 ms)
DEFAULT_STEP = 1e-3


#: in a worker: {archive (path, size, mtime): (its extracted folder, the FMU cache of its FMUs)}
_UNPACKED: dict = {}


def unpacked(archive: Path):
    """This worker's extraction of ``archive`` (once per version of it) and the ``FmuCache`` of its FMUs,
    both kept for the worker's lifetime, as a sweep's worker keeps its model (``sweep.runner``): a run
    then costs its FMUs' instantiation and stepping, not their extraction."""
    import atexit
    import shutil
    import tempfile

    from sspmaster.fmus import FmuCache
    from sspmaster.ssp.archive import safe_extract

    st = archive.stat()
    key = (str(archive.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _UNPACKED:
        root = Path(tempfile.mkdtemp(prefix="ftq_experiment_"))
        atexit.register(shutil.rmtree, root, True)
        safe_extract(archive, root)
        cache = FmuCache()
        atexit.register(cache.close)
        _UNPACKED[key] = (root, cache)
    return _UNPACKED[key]


def execute(run: Run) -> Run:
    """Run one experiment through the FMUs (each run instantiates FMUs of its own, from this worker's
    extraction of its archive: ``unpacked``); a failing FMU ends it with its partial results and status."""
    from types import SimpleNamespace

    import ftq_fmu
    from sspmaster.errors import FmuError

    from ..systems import ensure_system

    t0 = time.perf_counter()
    try:
        root, cache = unpacked(ensure_system(run.ssp))
        run.result = ftq_fmu.run(
            root,
            build=False,
            fmu_cache=cache,
            parameter_set=run.parameter_set,
            stop=run.stop,
            scenario=run.scenario,
            parameters=run.parameters or None,
            algorithm=run.algorithm,
            step=run.step,
            variables="all",
        )
    except FmuError as exc:
        run.result = SimpleNamespace(results=exc.partial)
        run.status, run.error = f"failed (exit {exc.exit_code})", str(exc).replace("\n", " ")
    run.wall = time.perf_counter() - t0
    run.metrics = run_metrics(run.result.results, t_from=10.0)
    return run


def expected_cost(run: Run) -> float:
    """A run's relative cost, for the order only: its communication steps (Gauss-Seidel's are made
    from Python, a third dearer) plus a fixed cost per run (loading and instantiating the FMUs)."""
    steps = run.stop / (run.step or DEFAULT_STEP)
    return steps * (1.3 if run.algorithm == "gauss-seidel" else 1.0) + 2000.0


class Workers:
    """Long-lived spawned worker processes, one per thread of the caller (each runs one job at a time).

    ``call(fn, item)`` runs ``fn(item)`` in the calling thread's worker; a worker that dies is replaced
    and the job retried once in the new one (``tries``), a second death raises ``FtqError``.  ``retire()``
    ends the calling thread's worker (the next job starts a fresh one).  The workers ignore SIGINT and
    exit with this process (``worker_init``); their temporary folders live in one folder removed by
    ``close``, so a killed worker leaves nothing behind."""

    def __init__(self, tries: int = 2) -> None:
        import tempfile

        self.tries = tries
        self.scratch = tempfile.mkdtemp(prefix="ftq_experiment_workers_")
        self._local = threading.local()
        self._lock = threading.Lock()
        self._pools: list = []

    def _pool(self):
        pool = getattr(self._local, "pool", None)
        if pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            context = multiprocessing.get_context("spawn")  # a clean interpreter, never a fork of this one
            pool = ProcessPoolExecutor(1, context, initializer=worker_init, initargs=(os.getpid(), self.scratch))
            self._local.pool = pool
            with self._lock:
                self._pools.append(pool)
        return pool

    def retire(self) -> None:
        """End the calling thread's worker, if it has one."""
        pool = getattr(self._local, "pool", None)
        self._local.pool = None
        if pool is not None:
            pool.shutdown(wait=True)

    def call(self, fn: Callable, item, name: str):
        from concurrent.futures.process import BrokenProcessPool

        for attempt in range(self.tries):
            try:
                return self._pool().submit(fn, item).result()
            except BrokenProcessPool as exc:
                self.retire()
                if attempt + 1 == self.tries:
                    raise FtqError(f"experiment {name}: its worker process died {self.tries} times ({exc})") from exc
        raise AssertionError("unreachable")

    def close(self) -> None:
        import shutil

        with self._lock:
            pools, self._pools = self._pools, []
        for pool in pools:
            pool.shutdown(wait=True, cancel_futures=True)
        shutil.rmtree(self.scratch, ignore_errors=True)


def run_in_workers(todo: Iterable, workers: int, fn: Callable = execute, cost: Callable = expected_cost) -> Iterator:
    """``fn(item)`` for each item of ``todo`` (each with a ``name``, and a ``status``: "ok", else the
    worker is retired after it) in ``workers`` long-lived worker processes, the dearest by ``cost``
    first, yielding each result as it ends."""
    from concurrent.futures import ThreadPoolExecutor, as_completed

    procs = Workers()

    def one(item):
        done = procs.call(fn, item, item.name)
        if done.status != "ok":  # whatever a failing FMU left in its worker goes with it
            procs.retire()
        return done

    pool = ThreadPoolExecutor(max_workers=max(1, workers))
    try:
        futures = [pool.submit(one, item) for item in sorted(todo, key=cost, reverse=True)]
        for fut in as_completed(futures):
            yield fut.result()
    finally:  # an error or an interrupt: the runs not yet started are not started, the others end
        pool.shutdown(wait=True, cancel_futures=True)
        procs.close()


def run_isolated(todo: list[Run], workers: int = 2):
    """Run the experiments in ``workers`` worker processes, yielding each as it ends: an FMU that fails
    (the alpha = 40 noise run stops at a singularity) or a worker that dies cannot disturb another run
    or the process that draws the figures (the module docstring)."""
    from ..systems import ensure_system

    for r in todo:  # build once, here, before the workers open the archives
        ensure_system(r.ssp)
    yield from run_in_workers(todo, workers)
