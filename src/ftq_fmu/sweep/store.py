"""A results store that loses nothing: one CSV row per finished case, appended as it completes.

Each row is written with a single ``write`` of one line followed by flush and fsync, so a killed
sweep leaves only whole rows; a torn last line (if any) is ignored on reading.  Rerunning a sweep
skips every case already in the file (finished or failed).
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

COLUMNS_FIXED = ["case", "status", "error", "wall_s"]


class ResultsStore:
    def __init__(self, out: str | Path, param_names: list[str], metric_names: list[str]) -> None:
        self.dir = Path(out)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / "metrics.csv"
        self.columns = COLUMNS_FIXED + list(param_names) + list(metric_names)
        if self.path.exists() and self.path.stat().st_size:
            with self.path.open(newline="") as fh:
                header = next(csv.reader(fh), None)
            if header and header != self.columns:
                raise ValueError(f"{self.path} holds a different sweep (columns {header[:6]}...); use another --out")
        else:
            self._append(self.columns)

    def _append(self, row: list) -> None:
        buf = io.StringIO()
        csv.writer(buf).writerow(row)
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, buf.getvalue().encode())
            os.fsync(fd)
        finally:
            os.close(fd)

    def rows(self) -> list[dict]:
        if not self.path.exists():
            return []
        text = self.path.read_text()
        if not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]  # a torn last line from a kill
        rows = list(csv.DictReader(io.StringIO(text)))
        return [r for r in rows if r.get("case")]

    def done(self) -> set[str]:
        return {r["case"] for r in self.rows()}

    def add(self, record: dict) -> None:
        self._append([_fmt(record.get(c, "")) for c in self.columns])

    def write_meta(self, spec_dict: dict) -> None:
        (self.dir / "sweep.json").write_text(json.dumps(spec_dict, indent=2, default=str) + "\n")


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return "" if v is None else str(v)
