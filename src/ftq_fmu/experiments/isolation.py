"""Running the experiments, each in a process of its own (a failing FMU cannot disturb the others)."""

from __future__ import annotations

import os
import time

from ..errors import FtqError
from ..metrics import run_metrics
from ..sweep.executors import worker_init
from .registry import Run


def execute(run: Run) -> Run:
    """Run one experiment through the FMUs; a failing FMU ends it with its partial results and status."""
    from types import SimpleNamespace

    import ftq_fmu
    from sspmaster.errors import FmuError

    t0 = time.perf_counter()
    try:
        run.result = ftq_fmu.run(
            run.ssp,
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


def _execute_in_fresh_process(run: Run, tries: int = 2) -> Run:
    """One experiment in a new (spawned) process; a worker that dies is retried once, then reported."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    for attempt in range(tries):
        try:
            context = multiprocessing.get_context("spawn")  # the worker dies with this process (worker_init)
            with ProcessPoolExecutor(1, context, initializer=worker_init, initargs=(os.getpid(),)) as pool:
                return pool.submit(execute, run).result()
        except BrokenProcessPool as exc:
            if attempt + 1 == tries:
                raise FtqError(f"experiment {run.name}: its worker process died twice ({exc})") from exc
    raise AssertionError("unreachable")


def run_isolated(todo: list[Run], workers: int = 2):
    """Run each experiment in a process of its own, ``workers`` at a time, yielding each as it ends: an FMU
    that fails (the alpha = 40 noise run stops at a singularity) cannot disturb another run or the
    process that draws the figures."""
    from concurrent.futures import ThreadPoolExecutor, as_completed

    from ..systems import ensure_system

    for r in todo:  # build once, here, before the workers open the archives
        ensure_system(r.ssp)
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        for fut in as_completed([pool.submit(_execute_in_fresh_process, r) for r in todo]):
            yield fut.result()
