"""Figs. 4-13 and the claims' figures drawn in worker processes while the sweeps run.

Drawing them (``plots.draw``: PNG and PDF of every run's full time series) is half a minute of one
core; the sweeps after the runs keep their own workers busy, so the figures are drawn beside them
instead of after them.  The same figures, drawn by the same code from the same arrays: only the
process differs.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..plots import draw
from .registry import IMPULSE_WINDOW


def window(fig) -> tuple | None:
    """The span a figure marks: the impulse's on Fig. 13."""
    return IMPULSE_WINDOW if fig.name == "fig13" else None


def draw_one(fig, out: Path) -> Path:
    """Draw ``fig`` into ``out`` (in a worker process); its path."""
    return draw(fig, out, window(fig))


class DrawnAside:
    """Start drawing ``figs`` into ``out`` in ``workers`` spawned worker processes; ``wait()`` sets each
    figure's ``path`` as ``draw`` does (raising what drawing one raised), ``close()`` ends the workers
    (the figures not yet begun are not drawn).  A figure whose worker died is drawn in this process."""

    def __init__(self, figs: list, out: Path, workers: int) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from ..sweep.executors import worker_init

        self.figs, self.out = figs, Path(out)
        context = multiprocessing.get_context("spawn")
        n = max(1, min(workers, len(figs)))
        self.pool = ProcessPoolExecutor(n, context, initializer=worker_init, initargs=(os.getpid(),))
        self.futures = [self.pool.submit(draw_one, f, self.out) for f in figs]

    def wait(self) -> None:
        from concurrent.futures.process import BrokenProcessPool

        for fig, fut in zip(self.figs, self.futures):
            try:
                fig.path = fut.result()
            except BrokenProcessPool:
                draw(fig, self.out, window(fig))

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)
