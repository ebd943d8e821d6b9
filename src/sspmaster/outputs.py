"""Result files that are whole or absent: one writer at a time, committed by an atomic rename.

``OutputFile(path)`` reserves ``path`` before any work starts: it checks that ``path`` is no folder
and that its folder can be written, and takes an exclusive lock on ``path.part``, the file the
content is written into.  A second writer to the same ``path`` (another run, terminal or sweep
worker) is refused at once with an ``OutputError`` (exit code 4), never interleaved.  ``commit``
flushes the part to disk and renames it over ``path``; ``discard`` removes it.  Either way the lock
goes with the file, so a reader of ``path`` only ever sees a complete file (the previous one until
the rename).  As a context manager it commits on success and discards on an exception.

``OutputSet`` reserves several files first and commits them together at the end, so a command
that writes several results (an SSV, its certificates and a JSON file) checks every path before it
computes and leaves none of them half-updated when one fails.
"""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path

from .errors import OptionError, OutputError


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


class OutputFile:
    """A reserved result file (see the module docstring); ``what`` names it in messages."""

    def __init__(self, path: str | Path, what: str = "output") -> None:
        self.path = Path(path)
        self.what = what
        self.part = self.path.with_name(self.path.name + ".part")
        self.fd: int | None = None
        if self.path.is_dir():
            raise OutputError(f"{what} {self.path} is a folder; give a file name")
        self.made = [p for p in (self.path.parent, *self.path.parent.parents) if not p.exists()]  # to undo
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            self._unmake()
            raise OutputError(f"{what} {self.path}: cannot create its folder: {_reason(exc)}") from None
        while True:
            try:
                fd = os.open(self.part, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                self._unmake()
                raise OutputError(f"{what} {self.path}: cannot write {self.part.name}: {_reason(exc)}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                self._unmake()
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                    raise OutputError(
                        f"{what} {self.path} is being written by another run (its {self.part.name} is locked); "
                        "wait for that run or choose another output"
                    ) from None
                raise OutputError(f"{what} {self.path}: cannot lock {self.part.name}: {_reason(exc)}") from None
            try:  # the part we locked may have been renamed into place by the writer before us
                same = os.fstat(fd).st_ino == os.stat(self.part).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        self.fd = fd

    @property
    def open(self) -> bool:
        return self.fd is not None

    def text(self):
        """A text file on the part (its own descriptor; the lock stays with ``fd``)."""
        return os.fdopen(os.dup(self.fd), "w", newline="", encoding="utf-8")

    def write_bytes(self, data: bytes) -> None:
        try:
            os.ftruncate(self.fd, 0)
            view = memoryview(data)
            offset = 0
            while offset < len(view):
                offset += os.pwrite(self.fd, view[offset:], offset)
        except OSError as exc:
            self.discard()
            raise OutputError(f"{self.what} {self.path}: writing failed: {_reason(exc)}; nothing written") from None

    def write_text(self, text: str) -> None:
        self.write_bytes(text.encode("utf-8"))

    def commit(self) -> Path:
        """Flush the part to disk and rename it over ``path``."""
        if self.fd is None:
            raise OutputError(f"{self.what} {self.path}: already committed or discarded")
        try:
            os.fsync(self.fd)
            os.replace(self.part, self.path)
        except OSError as exc:
            self.discard()
            raise OutputError(f"{self.what} {self.path}: writing failed: {_reason(exc)}; nothing written") from None
        try:
            dir_fd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dir_fd)
            finally:
                os.close(dir_fd)
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None
        return self.path

    def discard(self) -> None:
        """Remove the part (if it is still ours) and the folders made for it, and release the lock;
        never raises."""
        if self.fd is None:
            return
        try:
            if os.fstat(self.fd).st_ino == os.stat(self.part).st_ino:
                os.unlink(self.part)
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None
        self._unmake()

    def _unmake(self) -> None:
        for folder in self.made:  # innermost first; only while empty
            try:
                folder.rmdir()
            except OSError:
                break
        self.made = []

    def __enter__(self) -> OutputFile:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None and self.fd is not None:
            self.commit()
        else:
            self.discard()
        return False


class OutputSet:
    """Several result files reserved at once (``add``), committed together (``commit``)."""

    def __init__(self) -> None:
        self.files: dict[Path, OutputFile] = {}

    def add(self, path: str | Path, what: str = "output") -> OutputFile:
        path = Path(path)
        key = Path(os.path.abspath(path))
        if key in self.files:
            return self.files[key]
        try:
            self.files[key] = OutputFile(path, what)
        except OutputError:
            self.discard()
            raise
        return self.files[key]

    def commit(self) -> list[Path]:
        try:
            return [f.commit() for f in self.files.values() if f.open]
        finally:
            self.discard()

    def discard(self) -> None:
        for f in self.files.values():
            f.discard()

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.commit()
        else:
            self.discard()
        return False


def _same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file (the same inode where both exist, else the same resolved path)."""
    try:
        return a.samefile(b)
    except OSError:
        return Path(a).resolve() == Path(b).resolve()


def check_paths(inputs: dict[str, Path | None], outputs: dict[str, Path | None], exempt=()) -> None:
    """Refuse, before any work, an output path that is one of the command's inputs or another of its
    outputs ({option: path}); ``exempt`` pairs (output option, input option) that may share a file
    (a checkpoint that a resumed run goes on writing)."""
    outs = [(o, p) for o, p in outputs.items() if p is not None]
    for o, p in outs:
        if not str(p) or Path(p).name in ("", ".", ".."):
            raise OptionError(f"{o} {str(p)!r} names no file; give a file name")
    for o, p in outs:
        for i, q in inputs.items():
            if q is not None and (o, i) not in exempt and _same_file(p, q):
                raise OptionError(f"{o} {p} is the command's input {i}: it would be overwritten; choose another path")
    for k, (o, p) in enumerate(outs):
        for o2, p2 in outs[k + 1 :]:
            if _same_file(p, p2):
                raise OptionError(f"{o} and {o2} name the same file {p}: choose two paths")
