"""A results store that loses nothing and shows nothing stale.

One CSV row per finished case, appended as it completes: each row is written with a single
``write`` of one line followed by fsync, so a killed sweep leaves only whole rows; a torn last line
(if any) is ignored on reading.  The store is keyed by a hash of the specification
(``sweep.json`` holds it): a folder that holds another specification's results is refused, with
the way out in the message.  Each row carries the hash of its case's parameters; rerunning the same
sweep skips exactly the cases whose rows match (finished or failed).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import shutil
from pathlib import Path

from ..errors import FtqError

COLUMNS_FIXED = ["case", "case_hash", "status", "error", "wall_s"]


class StaleStoreError(FtqError):
    exit_code = 2


def digest(data) -> str:
    """A stable hash of JSON-able data (sorted keys, shortest float repr)."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:16]


class ResultsStore:
    def __init__(
        self, out: str | Path, param_names: list[str], metric_names: list[str], spec_hash: str = "", fresh: bool = False
    ) -> None:
        self.dir = Path(out)
        self.path = self.dir / "metrics.csv"
        self.meta = self.dir / "sweep.json"
        self.spec_hash = spec_hash
        if fresh and self.dir.exists():
            for f in (self.path, self.meta):
                f.unlink(missing_ok=True)
            shutil.rmtree(self.dir / "cases", ignore_errors=True)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.columns = COLUMNS_FIXED + list(param_names) + list(metric_names)
        held = None
        if self.meta.exists():
            try:
                held = json.loads(self.meta.read_text()).get("spec_hash")
            except ValueError:
                held = "unreadable"
        has_rows = self.path.exists() and self.path.stat().st_size > 0
        if has_rows and held != spec_hash:
            raise StaleStoreError(
                f"{self.dir} holds the results of another sweep specification (hash {held}, this "
                f"one is {spec_hash}): use another --out, or --fresh to discard them"
            )
        if has_rows:
            with self.path.open(newline="") as fh:
                header = next(csv.reader(fh), None)
            if header != self.columns:
                raise StaleStoreError(f"{self.path} has columns {header[:6]}...; use another --out or --fresh")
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

    def done(self, cases=()) -> set[str]:
        """Ids of the given cases (``Case`` objects) whose stored row has their parameters' hash."""
        stored = {r["case"]: r.get("case_hash") for r in self.rows()}
        return {c.id for c in cases if stored.get(c.id) == case_hash(c.params)}

    def add(self, record: dict, params: dict | None = None) -> None:
        record = {**record, "case_hash": case_hash(params if params is not None else {})}
        self._append([_fmt(record.get(c, "")) for c in self.columns])

    def write_meta(self, spec_dict: dict) -> None:
        meta = {**spec_dict, "spec_hash": self.spec_hash}
        self.meta.write_text(json.dumps(meta, indent=2, default=str) + "\n")


def case_hash(params: dict) -> str:
    return digest(params)


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return "" if v is None else str(v)
