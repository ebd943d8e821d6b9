"""Observers see every communication point: record results, report progress."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import SspError
from ..timeseries import TimeSeries


class Observer:
    def start(self, ex) -> None: ...

    def observe(self, ex, k: int, t: float) -> None: ...

    def finish(self, ex, error: BaseException | None) -> None: ...


class Recorder(Observer):
    """Keeps chosen outputs (default: every Real output) at every ``decimation``-th point.

    Writes ``path`` as CSV in fmpy's format when the run ends, also when it fails, so nothing
    computed is lost; ``result`` holds the ``TimeSeries`` (``result.error`` set on failure).
    """

    def __init__(self, variables: list[str] | None = None, decimation: int = 1, path: str | Path | None = None):
        if int(decimation) < 1:
            raise ValueError(f"decimation must be >= 1, got {decimation!r}")
        self.variables = variables
        self.decimation = int(decimation)
        self.path = Path(path) if path else None
        self.result: TimeSeries | None = None

    def start(self, ex) -> None:
        names = list(ex.out_index) if self.variables is None else list(self.variables)
        unknown = [n for n in names if n not in ex.out_index]
        if unknown:
            raise SspError(f"cannot record {unknown}: not Real outputs of any component "
                           f"(outputs are e.g. {list(ex.out_index)[:5]})")  # fmt: skip
        self.names = names
        self.idx = np.array([ex.out_index[n] for n in names], dtype=np.intp)
        self.rows = np.empty((ex.n_steps // self.decimation + 1, len(names) + 1))
        self.count = 0

    def observe(self, ex, k: int, t: float) -> None:
        if k % self.decimation == 0:
            row = self.rows[self.count]
            row[0] = t
            row[1:] = ex.Y[self.idx]
            self.count += 1

    def finish(self, ex, error) -> None:
        if not hasattr(self, "rows"):
            return
        self.result = TimeSeries(["time", *self.names], self.rows[: self.count].copy(), error)
        if self.path is not None:
            self.result.to_csv(self.path)


class ProgressObserver(Observer):
    """A progress bar (tqdm) on stderr, updated every ``every`` steps."""

    def __init__(self, every: int = 500, disable: bool | None = None):
        self.every = every
        self.disable = (not sys.stderr.isatty()) if disable is None else disable

    def start(self, ex) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=ex.n_steps, unit="step", desc="co-simulation", disable=self.disable,
                        mininterval=0.5)  # fmt: skip
        self.last = 0

    def observe(self, ex, k: int, t: float) -> None:
        if k - self.last >= self.every or k == ex.n_steps:
            self.bar.update(k - self.last)
            self.bar.set_postfix_str(f"t={t:.3f}s", refresh=False)
            self.last = k

    def finish(self, ex, error) -> None:
        if hasattr(self, "bar"):
            self.bar.close()
