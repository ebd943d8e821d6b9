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
        sink.write(self)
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


def _formatters(types: list[str]):
    out = []
    for type_ in types:
        if type_ == "String":
            out.append(None)
        elif type_ in ("Integer", "Enumeration"):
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
    """Rows appended block by block to ``path`` (through ``path.part``, renamed when closed).

    With ``background=True`` (numeric columns only) the blocks go as raw float64 to a process of
    their own (``python -m ftq_fmu.csvwriter``) that formats and writes them, so the run does not
    wait for the formatting: on a machine with a free core the recording costs little more than
    copying the rows."""

    def __init__(self, path: str | Path, columns: list[str], types: list[str], background: bool = False) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.part = self.path.with_name(self.path.name + ".part")
        self.columns, self.types = list(columns), list(types)
        self.proc = None
        if background and "String" not in self.types:
            import json
            import subprocess
            import sys

            args = [str(self.part), json.dumps(self.columns), json.dumps(self.types)]
            self.proc = subprocess.Popen([sys.executable, "-m", "ftq_fmu.csvwriter", *args], stdin=subprocess.PIPE)
            try:  # a pipe that holds a few blocks, so that writing a block never waits for the formatting
                import fcntl

                fcntl.fcntl(self.proc.stdin.fileno(), 1031, 1 << 20)  # F_SETPIPE_SZ
            except (ImportError, OSError):
                pass
        else:
            self.fh = self.part.open("w", newline="")
            self.fh.write(header(self.columns))

    def write(self, block: TimeSeries) -> None:
        if self.proc is not None:
            self.proc.stdin.write(np.ascontiguousarray(block.data, dtype=np.float64).tobytes())
        else:
            for a in range(0, len(block.data), 2000):
                text = {k: v[a : a + 2000] for k, v in block.text.items()}
                self.fh.write(format_rows(block.data[a : a + 2000], self.types, self.columns, text))

    def close(self) -> Path:
        if self.proc is not None:
            self.proc.stdin.close()
            if self.proc.wait() != 0:
                raise OSError(f"the CSV writer for {self.path} failed (exit {self.proc.returncode})")
        else:
            self.fh.close()
        self.part.replace(self.path)
        return self.path


def header(columns: list[str]) -> str:
    return ",".join(f'"{c}"' for c in columns) + "\n"
