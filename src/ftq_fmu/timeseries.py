"""Named time series: the result of a run (monolithic or co-simulated), and its CSV form.

The CSV format is fmpy's: a header of quoted column names, ``"time"`` first, then one row per
recorded communication point with floats written exactly (shortest round-trip repr).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class TimeSeries:
    """``result["plant.X"]`` is a numpy array over ``result.time``; ``error`` is set on a partial run."""

    columns: list[str]
    data: np.ndarray
    error: Exception | None = None

    def __getitem__(self, name: str) -> np.ndarray:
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
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".part")
        with tmp.open("w", newline="") as fh:
            fh.write(",".join(f'"{c}"' for c in self.columns) + "\n")
            for row in self.data:
                fh.write(",".join(repr(float(v)) for v in row) + "\n")
        tmp.replace(path)
        return path

    @classmethod
    def from_csv(cls, path: str | Path) -> TimeSeries:
        with Path(path).open(newline="") as fh:
            rows = list(csv.reader(fh))
        return cls(rows[0], np.array(rows[1:], dtype=float).reshape(len(rows) - 1, len(rows[0])))
