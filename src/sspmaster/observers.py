"""Observers see every communication point through the execution's ``View``: record, report.

An observer works on time: ``observe(view, t)`` at every communication point (``view.step_size`` is
the step just taken, ``view.base_step`` the base step), ``force=True`` at a final point a terminate
request made.  To write one: subclass ``Observer`` and give it to ``Execution(observers=...)`` or
``run_system(consumers=...)`` for recorded blocks."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .connections import EXACT
from .errors import SspError
from .grid import step_count, step_index
from .timeseries import CsvSink, TimeSeries


class Observer:
    def start(self, view) -> None: ...

    def observe(self, view, t: float, force: bool = False) -> None: ...

    def finish(self, view, error: BaseException | None) -> None: ...


class Recorder(Observer):
    """Keeps chosen variables at every ``decimation``-th point, and at a final point forced by a
    terminate request.  ``variables``: a list of names; None (or ``"all"``) for every output of
    every component and every system connector; or a function that picks from that list.

    Rows are gathered in blocks of ``block`` rows; each full block goes to ``consumers`` (functions
    of a ``TimeSeries``), to the CSV ``output`` (written as the run goes, in a process of its own
    when the file will be large) and, with ``keep``, into ``result``.  With ``keep=False`` memory
    stays flat in the run's length.  The file is complete also when the run fails or is
    interrupted, up to the last good communication point, so nothing computed is lost
    (``result.error`` is then set); only when the file itself cannot be written (``OutputError``)
    is nothing left under its name.  ``output``: an ``outputs.OutputFile`` reserved before the run
    (the recorder commits or discards it), or None.  ``committed`` is the file once in place.
    """

    BACKGROUND_VALUES = 200_000  # from this many values on, the CSV is formatted in another process

    def __init__(
        self,
        variables=None,
        decimation: int = 1,
        output=None,
        keep: bool = True,
        block: int = 2048,
        consumers=(),
        keep_rows_before: float | None = None,
    ):
        if int(decimation) < 1:
            raise SspError(f"decimation must be a whole number >= 1, got {decimation!r}")
        self.variables = variables
        self.decimation = int(decimation)
        self.output = output
        self.committed: Path | None = None
        self.keep = keep
        self.block = int(block)
        self.consumers = list(consumers)
        self.result: TimeSeries | None = None
        self.columns: list[str] = []
        self.last_time: float | None = None  # of the last recorded point
        # a resumed run (checkpoint.py): the rows before this time come from the file ``output`` names
        self.keep_rows_before = keep_rows_before
        self.prefix = None

    def start(self, view) -> None:
        known = view.names()
        if self.variables is None or self.variables == "all":
            names = known
        elif callable(self.variables):
            names = list(self.variables(known))
        else:
            names = list(self.variables)
        known_set = set(known)
        unknown = [n for n in names if n not in known_set]
        if unknown:
            raise SspError(
                f"cannot record {unknown}: not outputs of any component nor system connectors (e.g. {known[:5]})"
            )
        self.names = names
        self.columns = ["time", *names]
        self.types = [view.type_of(n) for n in names]
        self.read = view.reader(names)
        exact = [view.store_type_of(n) in EXACT for n in names]  # strings and 64-bit integers
        self.text_names = [n for n, x in zip(names, exact) if x]
        self.numeric_at = [i + 1 for i, x in enumerate(exact) if not x]
        self.rows = np.empty((self.block, len(self.numeric_at) + 1))
        self.text: list[list] = []
        self.count = 0
        self.kept: list[TimeSeries] = []
        self.sink = None
        if self.output is not None and self.keep_rows_before is not None:
            self.prefix = _earlier_rows(self.output.path, self.columns, self.keep_rows_before)
        if self.output is not None:
            points = step_count(view.start_time, view.stop_time, view.base_step)
            values = (points // self.decimation + 1) * len(self.columns)
            types = ["Real", *self.types]
            # resuming into the interrupted CSV: the new rows go to a file of their own beside it, and
            # the whole file (earlier rows, then new ones) is written and synced before it replaces the
            # interrupted one (``_merge``): a failure anywhere leaves that file as it was
            into = self.output if self.prefix is None else _resumed_rows(self.output)
            self.sink = CsvSink(into.path, self.columns, types, values >= self.BACKGROUND_VALUES, into)

    def observe(self, view, t: float, force: bool = False) -> None:
        if force or self.decimation == 1 or step_index(t, view.start_time, view.base_step) % self.decimation == 0:
            self.last_time = t
            row = self.rows[self.count]
            row[0] = t
            strings = self.read(row[1:])
            if self.text_names:
                self.text.append(strings)
            self.count += 1
            if self.count == self.block:
                self._flush()

    def flush_before(self, t: float) -> None:
        """Pass the buffered rows before time ``t`` on (consumers, the file), keeping the rest: a
        checkpoint at t saves what the consumers made of the rows before it."""
        n = self.count
        if not n:
            return
        cut = int(np.searchsorted(self.rows[:n, 0], t, side="left"))
        if not cut:
            return
        rest, rest_text = self.rows[cut:n].copy(), self.text[cut:]
        self.count, self.text = cut, self.text[:cut]
        self._flush()
        self.rows[: len(rest)] = rest
        self.count, self.text = len(rest), rest_text

    def _flush(self) -> None:
        n = self.count
        if not n:
            return
        data = np.full((n, len(self.columns)), np.nan)
        data[:, 0] = self.rows[:n, 0]
        data[:, self.numeric_at] = self.rows[:n, 1:]
        text = {name: [row[j] for row in self.text] for j, name in enumerate(self.text_names)}
        block = TimeSeries(self.columns, data, None, ["Real", *self.types], text)
        for consume in self.consumers:
            consume(block)
        if self.sink is not None:
            self.sink.write(block)
        if self.keep:
            self.kept.append(block)
        self.count = 0
        self.text = []

    def finish(self, view, error) -> None:
        if not hasattr(self, "rows"):
            if self.output is not None:
                self.output.discard()
            return
        from .errors import OutputError

        if self.sink is not None and isinstance(error, OutputError):
            self.sink.discard()
            self.sink = None
        try:
            self._flush()
        except BaseException:
            if self.sink is not None:
                self.sink.discard()
            if self.output is not None:
                self.output.discard()
            raise
        if self.sink is not None:
            self.committed = self.sink.close()
            if self.prefix is not None:
                self.committed = _merge(self.output, self.prefix, self.committed)
        elif self.output is not None:
            self.output.discard()
        if self.keep:
            blocks = self.kept
            data = np.concatenate([b.data for b in blocks]) if blocks else np.empty((0, len(self.columns)))
            text = {n: [v for b in blocks for v in b.text[n]] for n in self.text_names}
            self.result = TimeSeries(self.columns, data, error, ["Real", *self.types], text)
            self.kept = []


def _earlier_rows(path: Path, columns: list[str], before: float):
    """The rows of an earlier run's CSV ``path`` with time < ``before``, in a temporary file (None if
    ``path`` does not exist); the file must have this run's columns."""
    import tempfile

    from .timeseries import header

    if not path.is_file():
        return None
    with open(path) as old:
        if old.readline() != header(columns):
            raise SspError(
                f"{path} has other columns than this run records: resume into another --output, or record "
                "the same variables"
            )
        kept = tempfile.TemporaryFile("w+")
        last = None
        for line in old:
            last = float(line.split(",", 1)[0])
            if last >= before:
                break
            kept.write(line)
        else:  # the file ends before the checkpoint: the rows in between were never written
            kept.close()
            raise SspError(
                f"{path} ends at t = {last!r} s, before the checkpoint's time: the rows in between are in no "
                "file; resume into another --output (it then starts at the checkpoint)"
            )
    kept.seek(0)
    return kept


def _resumed_rows(output):
    """Where a resumed run writes its new rows: ``.<name>.resumed`` beside ``output`` (reserved and
    locked as any output), until ``_merge`` puts the earlier rows before them."""
    from .outputs import OutputFile

    return OutputFile(output.path.with_name(f".{output.path.name}.resumed"), "CSV output")


def _merge(output, earlier, new: Path) -> Path:
    """The resumed run's CSV: the header and rows of ``new`` with the rows of ``earlier`` before them,
    written whole into ``output`` (the reserved interrupted file), synced, then renamed over it; the
    file of new rows removed.  A failure (a full disk) is an ``OutputError`` and leaves the
    interrupted file as it was."""
    import shutil

    from .errors import OutputError
    from .outputs import _reason

    try:
        with open(new, newline="", encoding="utf-8") as rows, output.text() as fh:
            fh.write(rows.readline())
            shutil.copyfileobj(earlier, fh)
            shutil.copyfileobj(rows, fh)
    except OSError as exc:
        output.discard()
        raise OutputError(
            f"CSV output {output.path}: writing the resumed file failed: {_reason(exc)}; the interrupted file "
            f"is as it was, and this run's rows are in {new}"
        ) from None
    finally:
        earlier.close()
    path = output.commit()  # fsync, rename; an OutputError leaves the interrupted file too
    new.unlink(missing_ok=True)
    return path


class ProgressObserver(Observer):
    """A progress bar (tqdm) on stderr, updated every ``every`` steps."""

    def __init__(self, every: int = 500, disable: bool | None = None):
        self.every = every
        self.disable = (not sys.stderr.isatty()) if disable is None else disable

    def start(self, view) -> None:
        from tqdm import tqdm

        self.n = step_count(view.start_time, view.stop_time, view.base_step)
        self.bar = tqdm(total=self.n, unit="step", desc="co-simulation", disable=self.disable, mininterval=0.5)
        self.last = 0

    def observe(self, view, t: float, force: bool = False) -> None:
        k = step_index(t, view.start_time, view.base_step)
        if k - self.last >= self.every or k == self.n or force:
            self.bar.update(k - self.last)
            self.bar.set_postfix_str(f"t={t:.3f}s", refresh=False)
            self.last = k

    def finish(self, view, error) -> None:
        if hasattr(self, "bar"):
            self.bar.close()
