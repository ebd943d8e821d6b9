"""Observers see every communication point through the execution's ``View``: record, report."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..errors import SspError
from ..timeseries import TimeSeries


class Observer:
    def start(self, view) -> None: ...

    def observe(self, view, k: int, t: float, force: bool = False) -> None: ...

    def finish(self, view, error: BaseException | None) -> None: ...


class Recorder(Observer):
    """Keeps chosen variables at every ``decimation``-th point, and at a final point forced by a
    terminate request.  ``variables``: a list of names; None (or ``"all"``) for every output of
    every component and every system connector; or a function that picks from that list.

    Writes ``path`` as CSV in fmpy's format when the run ends, also when it fails, so nothing
    computed is lost; ``result`` holds the ``TimeSeries`` (``result.error`` set on failure).
    """

    def __init__(self, variables: list[str] | None = None, decimation: int = 1, path: str | Path | None = None):
        if int(decimation) < 1:
            raise SspError(f"decimation must be a whole number >= 1, got {decimation!r}")
        self.variables = variables
        self.decimation = int(decimation)
        self.path = Path(path) if path else None
        self.result: TimeSeries | None = None

    def start(self, view) -> None:
        known = view.names()
        if self.variables is None or self.variables == "all":
            names = known
        elif callable(self.variables):
            names = list(self.variables(known))
        else:
            names = list(self.variables)
        unknown = [n for n in names if n not in known]
        if unknown:
            raise SspError(f"cannot record {unknown}: not outputs of any component nor system connectors "
                           f"(e.g. {known[:5]})")  # fmt: skip
        self.names = names
        self.types = [view.type_of(n) for n in names]
        self.read = view.reader(names)
        self.numeric = [n for n, t in zip(names, self.types) if t != "String"]
        self.text_names = [n for n, t in zip(names, self.types) if t == "String"]
        self.rows = np.empty((view.n_steps // self.decimation + 2, len(self.numeric) + 1))
        self.text: list[list] = []
        self.count = 0

    def observe(self, view, k: int, t: float, force: bool = False) -> None:
        if k % self.decimation == 0 or force:
            row = self.rows[self.count]
            row[0] = t
            strings = self.read(row[1:])
            if self.text_names:
                self.text.append(strings)
            self.count += 1

    def finish(self, view, error) -> None:
        if not hasattr(self, "rows"):
            return
        n = self.count
        data = np.full((n, len(self.names) + 1), np.nan)
        data[:, 0] = self.rows[:n, 0]
        numeric_at = [i + 1 for i, t in enumerate(self.types) if t != "String"]
        data[:, numeric_at] = self.rows[:n, 1:]
        text = {name: [row[j] for row in self.text] for j, name in enumerate(self.text_names)}
        self.result = TimeSeries(["time", *self.names], data, error, ["Real", *self.types], text)
        if self.path is not None:
            self.result.to_csv(self.path)


class ProgressObserver(Observer):
    """A progress bar (tqdm) on stderr, updated every ``every`` steps."""

    def __init__(self, every: int = 500, disable: bool | None = None):
        self.every = every
        self.disable = (not sys.stderr.isatty()) if disable is None else disable

    def start(self, view) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=view.n_steps, unit="step", desc="co-simulation", disable=self.disable,
                        mininterval=0.5)  # fmt: skip
        self.last = 0
        self.n = view.n_steps

    def observe(self, view, k: int, t: float, force: bool = False) -> None:
        if k - self.last >= self.every or k == self.n or force:
            self.bar.update(k - self.last)
            self.bar.set_postfix_str(f"t={t:.3f}s", refresh=False)
            self.last = k

    def finish(self, view, error) -> None:
        if hasattr(self, "bar"):
            self.bar.close()
