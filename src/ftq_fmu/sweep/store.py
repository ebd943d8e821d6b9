"""A results store that loses nothing and shows nothing stale.

One CSV row per finished case, appended as it completes: each row is written with a single
``write`` of one line followed by fsync, so a killed sweep leaves at most one torn last line.  On
opening, a torn last line, and any row whose field count is not the header's, is cut from the file
(with a warning naming the case), so its case runs again and nothing is glued onto it.  The store is
keyed by a hash of the specification (``sweep.json`` holds it): a folder that holds another
specification's results is refused, with the way out in the message.  Each row carries the hash of
its case's parameters; rerunning the same sweep skips exactly the cases whose rows match (finished
or failed).  One sweep at a time writes a folder: the store holds an exclusive lock on
``DIR/.sweep.lock`` while it is open, and a second sweep on the same folder is refused
(``OutputError``, exit code 4) instead of running every case twice.
"""

from __future__ import annotations

import csv
import fcntl
import hashlib
import io
import json
import os
import shutil
import sys
from pathlib import Path

from sspmaster.errors import OutputError

from ..errors import FtqError

COLUMNS_FIXED = ["case", "case_hash", "status", "error", "wall_s"]
LOCK_NAME = ".sweep.lock"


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
        self.expected: dict[str, str] | None = None  # case id -> its parameters' hash (``expect``)
        self._warned: set[str] = set()
        self._lock()
        if fresh and self.dir.exists():
            for f in (self.path, self.meta):
                f.unlink(missing_ok=True)
            shutil.rmtree(self.dir / "cases", ignore_errors=True)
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
                raise StaleStoreError(f"{self.path} has columns {(header or [])[:6]}...; use another --out or --fresh")
            self.repaired = self._repair()
        else:
            self.path.unlink(missing_ok=True)
            self._append(self.columns)

    def _lock(self) -> None:
        self._lock_fd = None
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            self._lock_fd = os.open(self.dir / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise OutputError(f"results folder {self.dir}: cannot write: {exc.strerror or exc}") from None
        try:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(self._lock_fd, 64, 0).decode(errors="replace").strip()
            os.close(self._lock_fd)
            self._lock_fd = None
            raise OutputError(
                f"results folder {self.dir} is being written by another sweep ({holder or 'pid unknown'}); "
                "wait for it, or use another --out"
            ) from None
        os.ftruncate(self._lock_fd, 0)
        os.pwrite(self._lock_fd, f"pid {os.getpid()}\n".encode(), 0)

    def close(self) -> None:
        """Release the folder's lock (also at exit, or when the store is collected)."""
        fd, self._lock_fd = getattr(self, "_lock_fd", None), None
        if fd is not None:
            os.close(fd)

    def __del__(self) -> None:
        self.close()

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _repair(self) -> list[str]:
        """Cut a torn last line and rows of the wrong width from the file; return the cases dropped."""
        data = self.path.read_bytes()
        lines = data.decode("utf-8", "replace").splitlines(keepends=True)
        keep, dropped = [], []
        for i, line in enumerate(lines):
            fields = next(csv.reader([line]), [])
            whole = line.endswith("\n") and len(fields) == len(self.columns)
            if i == 0 or whole:
                keep.append(line)
            else:
                dropped.append(fields[0] if fields else f"line {i + 1}")
        if dropped:
            tmp = self.path.with_name(self.path.name + ".repair")
            tmp.write_text("".join(keep), newline="")
            os.replace(tmp, self.path)
            print(
                f"warning: {self.path}: dropped {len(dropped)} torn or malformed row(s) ({', '.join(dropped[:5])}); "
                "those cases run again",
                file=sys.stderr,
            )
        return dropped

    def _append(self, row: list) -> None:
        buf = io.StringIO()
        csv.writer(buf).writerow(row)
        data = buf.getvalue().encode()
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                if os.write(fd, data) != len(data):
                    raise OSError(28, "a short write (the disk full?)")
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:  # a torn row is cut when the folder is next opened
            raise OutputError(f"{self.path}: writing a row failed: {exc.strerror or exc}") from None

    def rows(self) -> list[dict]:
        """The stored rows (the last one per case), whole rows only."""
        if not self.path.exists():
            return []
        text = self.path.read_text()
        if not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]  # a torn last line from a kill
        reader = csv.reader(io.StringIO(text))
        header = next(reader, None) or []
        latest = {}
        for fields in reader:
            if len(fields) == len(header) and fields[0]:
                latest[fields[0]] = dict(zip(header, fields))
        if self.expected is not None:
            foreign = sorted(c for c, r in latest.items() if self.expected.get(c) != r.get("case_hash"))
            new = [c for c in foreign if c not in self._warned]
            if new:
                self._warned.update(new)
                print(
                    f"warning: {self.path}: ignoring {len(new)} rows that are not this sweep's cases (another case "
                    f"id, or other values for it): {', '.join(new[:8])}{' ...' if len(new) > 8 else ''}",
                    file=sys.stderr,
                )
            for c in foreign:
                del latest[c]
        return list(latest.values())

    def expect(self, cases) -> None:
        """The sweep's cases (``Case`` objects): ``rows`` then gives only their rows."""
        self.expected = {c.id: case_hash(c.params) for c in cases}

    def done(self, cases=()) -> set[str]:
        """Ids of the given cases (``Case`` objects) whose stored row has their parameters' hash."""
        stored = {r["case"]: r.get("case_hash") for r in self.rows()}
        return {c.id for c in cases if stored.get(c.id) == case_hash(c.params)}

    def add(self, record: dict, params: dict | None = None) -> None:
        record = {**record, "case_hash": case_hash(params if params is not None else {})}
        self._append([_fmt(record.get(c, "")) for c in self.columns])

    def write_meta(self, spec_dict: dict) -> None:
        meta = {**spec_dict, "spec_hash": self.spec_hash}
        tmp = self.meta.with_name(self.meta.name + ".part")
        tmp.write_text(json.dumps(meta, indent=2, default=str) + "\n")
        os.replace(tmp, self.meta)


def case_hash(params: dict) -> str:
    return digest(params)


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return "" if v is None else str(v)
