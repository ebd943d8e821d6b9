"""Named time series: the result of a run (monolithic or co-simulated), and its CSV form.

The CSV format is fmpy's: a header of quoted column names, ``"time"`` first, then one row per
recorded communication point; each column in the form fmpy writes its type: Real as the shortest
round-trip repr, Integer (and Enumeration) as an integer, Boolean as ``True``/``False``, String
as the text (quoted by the csv rules when it holds a comma, quote or newline).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class TimeSeries:
    """``result["plant.X"]`` is a numpy array over ``result.time``; ``error`` is set on a partial run.

    ``data`` is float64 for every column (Integer and Boolean values are exact in it; String
    columns hold NaN there and their values in ``text``); ``types`` gives each column's FMI type.
    """

    columns: list[str]
    data: np.ndarray
    error: Exception | None = None
    types: list[str] | None = None
    text: dict[str, list[str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.types is None:
            self.types = ["Real"] * len(self.columns)

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.text:
            return np.array(self.text[name], dtype=object)
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"no column {name!r}; columns are {self.columns}") from None

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    @property
    def time(self) -> np.ndarray:
        return self["time"]

    def to_csv(self, path: str | Path) -> Path:
        sink = CsvSink(path, self.columns, self.types)
        try:
            sink.write(self)
        except BaseException:
            sink.discard()
            raise
        return sink.close()

    @classmethod
    def from_csv(cls, path: str | Path) -> TimeSeries:
        with Path(path).open(newline="") as fh:
            rows = list(csv.reader(fh))
        columns, body = rows[0], rows[1:]
        data = np.full((len(body), len(columns)), np.nan)
        types, text = [], {}
        for j, name in enumerate(columns):
            cells = [r[j] for r in body]
            if cells and all(c in ("True", "False") for c in cells):
                data[:, j] = [c == "True" for c in cells]
                types.append("Boolean")
                continue
            try:
                data[:, j] = [float(c) for c in cells]
                types.append("Real")
            except ValueError:
                text[name] = cells
                types.append("String")
        return cls(columns, data, None, types, text)


#: the integer types of FMI 2.0 and 3.0 (written without a fraction)
_INTEGERS = {"Integer", "Enumeration", *(f"{u}Int{n}" for u in ("", "U") for n in (8, 16, 32, 64))}


def _formatters(types: list[str]):
    out = []
    for type_ in types:
        if type_ == "String":
            out.append(None)
        elif type_ in _INTEGERS:
            out.append(lambda v: str(int(v)))
        elif type_ == "Boolean":
            out.append(lambda v: "True" if v else "False")
        else:
            out.append(repr)
    return out


def format_rows(data: np.ndarray, types: list[str], columns: list[str], text: dict | None = None) -> str:
    """CSV lines of ``data`` (one per row), each column in fmpy's form for its type."""
    rows = data.tolist()
    if all(t == "Real" for t in types):  # the common case: one repr per value
        return "".join(",".join(map(repr, row)) + "\n" for row in rows)
    fmts = _formatters(types)
    text_cols = [(j, (text or {})[c]) for j, c in enumerate(columns) if c in (text or {})]
    for j, _ in text_cols:  # written from the exact values (strings, 64-bit integers)
        fmts[j] = None
    out = []
    for i, row in enumerate(rows):
        cells = [f(v) if f is not None else "" for f, v in zip(fmts, row)]
        for j, values in text_cols:
            buf = io.StringIO()
            csv.writer(buf, lineterminator="").writerow([values[i]])
            cells[j] = buf.getvalue()
        out.append(",".join(cells) + "\n")
    return "".join(out)


class CsvSink:
    """Rows appended block by block to ``path``, which stays whole or absent (``outputs.OutputFile``:
    written into the locked ``path.part``, renamed over ``path`` by ``close``; ``discard`` drops it).

    ``output`` is an ``OutputFile`` reserved earlier (so that a run checks its result path before it
    computes), else ``path`` is reserved here.  With ``background=True`` (numeric columns only) the
    blocks go as raw float64 to a process of its own (``python -m sspmaster.csvwriter``, in a session
    of its own so that a Ctrl-C to the terminal's process group does not reach it) that formats and
    writes them, so the run does not wait for the formatting.  A failed write (the disk full, say)
    is an ``OutputError`` and nothing is left under ``path``."""

    def __init__(
        self, path: str | Path, columns: list[str], types: list[str], background: bool = False, output=None
    ) -> None:
        from .outputs import OutputFile

        self.out = output if output is not None else OutputFile(path, "CSV output")
        self.path = self.out.path
        self.columns, self.types = list(columns), list(types)
        self.proc = None
        self.fh = None
        if background and "String" not in self.types:
            import json
            import subprocess
            import sys

            self.proc = subprocess.Popen(
                [sys.executable, "-m", "sspmaster.csvwriter", str(self.out.fd)],
                stdin=subprocess.PIPE,
                stderr=subprocess.PIPE,
                pass_fds=(self.out.fd,),
                start_new_session=True,
            )
            try:  # a pipe that holds a few blocks, so that writing a block never waits for the formatting
                import fcntl

                fcntl.fcntl(self.proc.stdin.fileno(), 1031, 1 << 20)  # F_SETPIPE_SZ
            except (ImportError, OSError):
                pass
            described = json.dumps({"columns": self.columns, "types": self.types}) + "\n"
            self._guard(self.proc.stdin.write, described.encode())  # the header, on stdin (see csvwriter)
        else:
            self.fh = self.out.text()
            self._guard(self.fh.write, header(self.columns))

    def _guard(self, fn, *args):
        try:
            return fn(*args)
        except OSError as exc:
            self.discard()
            from .errors import OutputError

            raise OutputError(
                f"CSV output {self.path}: writing failed: {exc.strerror or exc}; no result file written"
            ) from None

    def write(self, block: TimeSeries) -> None:
        if self.proc is not None:
            data = np.ascontiguousarray(block.data, dtype=np.float64).tobytes()
            try:
                self.proc.stdin.write(data)
            except OSError:  # the writer died (its reason comes from its stderr)
                self._writer_failed()
        else:
            for a in range(0, len(block.data), 2000):
                text = {k: v[a : a + 2000] for k, v in block.text.items()}
                self._guard(self.fh.write, format_rows(block.data[a : a + 2000], self.types, self.columns, text))

    def _writer_failed(self):
        from .errors import OutputError

        proc, self.proc = self.proc, None
        try:
            proc.stdin.close()
        except OSError:
            pass
        proc.wait()
        reason = proc.stderr.read().decode(errors="replace").strip().splitlines()
        proc.stderr.close()
        self.out.discard()
        why = reason[-1] if reason else f"exit {proc.returncode}"
        raise OutputError(f"CSV output {self.path}: writing failed: {why}; no result file written")

    def close(self) -> Path:
        """Finish writing and put the file in place under ``path``."""
        if self.proc is not None:
            try:
                self.proc.stdin.close()
            except OSError:
                self._writer_failed()
            if self.proc.wait() != 0:
                self._writer_failed()
            self.proc.stderr.close()
            self.proc = None
        elif self.fh is not None:
            self._guard(self.fh.close)
            self.fh = None
        return self.out.commit()

    def discard(self) -> None:
        """Drop what was written; nothing is left under ``path``.  Never raises."""
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            for stream in (self.proc.stdin, self.proc.stderr):
                try:
                    stream.close()
                except OSError:
                    pass
            self.proc = None
        if self.fh is not None:
            try:
                self.fh.close()
            except OSError:
                pass
            self.fh = None
        self.out.discard()


def header(columns: list[str]) -> str:
    return ",".join(f'"{c}"' for c in columns) + "\n"
