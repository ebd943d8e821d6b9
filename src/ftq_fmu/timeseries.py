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

    def _formatters(self):
        out = []
        for name, type_ in zip(self.columns, self.types):
            if name in self.text:
                out.append(None)
            elif type_ in ("Integer", "Enumeration"):
                out.append(lambda v: str(int(v)))
            elif type_ == "Boolean":
                out.append(lambda v: "True" if v else "False")
            else:
                out.append(lambda v: repr(float(v)))
        return out

    def to_csv(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".part")
        with tmp.open("w", newline="") as fh:
            fh.write(",".join(f'"{c}"' for c in self.columns) + "\n")
            if all(t == "Real" for t in self.types):  # the common case: one repr per value, in blocks
                for a in range(0, len(self.data), 2000):
                    fh.write("".join(",".join(map(repr, row)) + "\n" for row in self.data[a : a + 2000].tolist()))
            else:
                self._write_typed_rows(fh)
        tmp.replace(path)
        return path

    def _write_typed_rows(self, fh) -> None:
        fmts = self._formatters()
        text_cols = [(j, self.text[c]) for j, c in enumerate(self.columns) if c in self.text]
        for i, row in enumerate(self.data.tolist()):
            cells = [f(v) if f is not None else "" for f, v in zip(fmts, row)]
            for j, values in text_cols:
                buf = io.StringIO()
                csv.writer(buf, lineterminator="").writerow([values[i]])
                cells[j] = buf.getvalue()
            fh.write(",".join(cells) + "\n")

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
