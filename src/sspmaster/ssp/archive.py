"""Safe extraction of SSP archives and of the FMUs inside them, within documented limits.

Refused, before anything is written where possible: entries with absolute paths, drive letters,
backslashes or ``..`` components (zip-slip); symbolic links; more than ``Limits.entries`` entries;
an archive whose declared sizes exceed what is left of the run's budget; an entry of more than
64 KiB, or the smaller entries together when they hold more than 16 MiB, whose compression ratio
exceeds ``Limits.ratio`` (zip bombs, also one made of many small entries).  While decompressing,
the bytes are counted, not trusted from the headers: an entry that inflates beyond its declared
size is refused.

**The budget is per run**: every extraction in one run (the SSP archive and each of its
components' FMUs, also several components of one FMU) draws on one ``extract_bytes`` budget.
``use_limits(limits)`` opens such a budget for a block (``run.open_model`` does, for a run);
outside one, each extraction gets a budget of its own.  ``check_model_description`` applies the
limits on a ``modelDescription.xml`` (size, number of variables) before it is parsed.

| limit                      | default   | what                                                         |
|----------------------------|-----------|--------------------------------------------------------------|
| ``extract_bytes``          | 1 GiB     | bytes extracted per run, archive and every FMU together      |
| ``entries``                | 10 000    | entries of one archive                                       |
| ``ratio``                  | 200       | compression ratio of an entry over 64 KiB, or of the smaller |
|                            |           | entries together                                             |
| ``model_description_bytes``| 32 MiB    | size of one ``modelDescription.xml``                         |
| ``variables``              | 100 000   | variables of one FMU                                         |

Raise them with ``--limit NAME=VALUE`` (the master's command lines; ``1e9``, ``2GiB`` and ``512MB``
are understood) or ``limits=Limits(...)`` in Python.
"""

from __future__ import annotations

import contextvars
import re
import shutil
import stat
import tempfile
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass, fields, replace
from pathlib import Path, PurePosixPath

from ..errors import SspError

_CHUNK = 1 << 20
_RATIO_ENTRY = 64 << 10  # entries from this size on are checked for their compression ratio
_RATIO_ARCHIVE = 16 << 20  # archives from this (declared) size on are checked as a whole


@dataclass(frozen=True)
class Limits:
    """What one run may extract and parse (see the module docstring)."""

    extract_bytes: int = 1 << 30
    entries: int = 10_000
    ratio: float = 200.0
    model_description_bytes: int = 32 << 20
    variables: int = 100_000

    @classmethod
    def names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    def shown(self, name: str) -> str:
        """The limit as a person reads it: sizes in binary units ("1 GiB"), counts with their digits."""
        value = getattr(self, name)
        if name.endswith("_bytes"):
            for unit, size in (("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
                if value >= size and value % size == 0:
                    return f"{value // size} {unit}"
            return f"{value:,} bytes"
        return f"{value:g}" if isinstance(value, float) else f"{value:,}"

    def with_text(self, items) -> Limits:
        """These limits with ``NAME=VALUE`` items applied (``--limit``); a bad item is an SspError."""
        out = self
        for item in items or []:
            name, sep, text = item.partition("=")
            name = name.strip().replace("-", "_")
            if not sep or name not in self.names():
                raise SspError(f"--limit {item!r}: expected NAME=VALUE with NAME one of {', '.join(self.names())}")
            out = replace(out, **{name: _amount(text, item, float if name == "ratio" else int)})
        return out


_UNITS = {"": 1, "K": 1e3, "M": 1e6, "G": 1e9, "T": 1e12, "KI": 1 << 10, "MI": 1 << 20, "GI": 1 << 30, "TI": 1 << 40}


def _amount(text: str, item: str, kind):
    m = re.fullmatch(r"\s*([0-9.eE+]+)\s*([kKmMgGtT]i?)?[bB]?\s*", text)
    try:
        value = float(m.group(1)) * _UNITS[(m.group(2) or "").upper()] if m else float("nan")
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise SspError(f"--limit {item!r}: {text!r} is not a positive amount")
    return kind(value)


DEFAULT_LIMITS = Limits()


class Budget:
    """The bytes a run may still extract."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.used = 0

    def take(self, n: int, label: str, what: str, keep: bool = True) -> None:
        """Count ``n`` more bytes (``keep=False``: only check that they would fit)."""
        if self.used + n > self.limits.extract_bytes:
            raise SspError(
                f"{what} would bring the bytes extracted by this run to {self.used + n:,}, over the limit of "
                f"{self.limits.extract_bytes:,} (--limit extract_bytes=... raises it)",
                label,
            )
        if keep:
            self.used += n


_CURRENT: contextvars.ContextVar[Budget | None] = contextvars.ContextVar("sspmaster_extraction_budget", default=None)


@contextmanager
def use_limits(limits: Limits | None = None):
    """One extraction budget (and these limits) for every extraction in the block; nested blocks share
    the outer budget unless they give limits of their own."""
    if limits is None and _CURRENT.get() is not None:
        yield _CURRENT.get()
        return
    token = _CURRENT.set(Budget(limits or DEFAULT_LIMITS))
    try:
        yield _CURRENT.get()
    finally:
        _CURRENT.reset(token)


def current_limits() -> Limits:
    budget = _CURRENT.get()
    return budget.limits if budget is not None else DEFAULT_LIMITS


def _check_name(name: str, label: str) -> PurePosixPath:
    if "\\" in name or name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        raise SspError(f"unsafe entry name {name!r} (absolute path or backslash)", label)
    p = PurePosixPath(name)
    if any(part == ".." for part in p.parts):
        raise SspError(f"unsafe entry name {name!r} would escape the extraction folder", label)
    return p


def _check_sizes(infos, budget: Budget, label: str) -> None:
    """Refuse an archive by its declared sizes, before anything is written."""
    limits = budget.limits
    if len(infos) > limits.entries:
        raise SspError(f"{len(infos)} entries exceed the limit of {limits.entries} (--limit entries=...)", label)
    declared = small = small_packed = n_small = 0
    for info in infos:
        if info.is_dir():
            continue
        declared += info.file_size
        if info.file_size <= _RATIO_ENTRY:  # too small to judge alone: judged together below
            small, small_packed, n_small = small + info.file_size, small_packed + info.compress_size, n_small + 1
        elif info.file_size > limits.ratio * max(info.compress_size, 1):
            raise SspError(
                f"entry {info.filename!r} has a suspicious compression ratio ({info.file_size:,} bytes from "
                f"{info.compress_size:,}; zip bomb?, --limit ratio=... raises the limit of {limits.ratio:g})",
                label,
            )
    if small > _RATIO_ARCHIVE and small > limits.ratio * max(small_packed, 1):
        raise SspError(
            f"the archive has a suspicious compression ratio ({small:,} bytes in {n_small} small entries from "
            f"{small_packed:,}; zip bomb?, --limit ratio=... raises the limit of {limits.ratio:g})",
            label,
        )
    budget.take(declared, label, f"extracting {declared:,} bytes", keep=False)  # counted as the bytes arrive


def safe_extract(archive: Path, dest: Path, label: str | None = None) -> None:
    """Extract ``archive`` into ``dest`` or raise SspError without writing outside ``dest``."""
    label = label or str(archive)
    if not zipfile.is_zipfile(archive):
        raise SspError("not a zip archive", label)
    dest = dest.resolve()
    with use_limits() as budget:
        try:
            with zipfile.ZipFile(archive) as zf:
                infos = zf.infolist()
                _check_sizes(infos, budget, label)
                for info in infos:
                    _extract_entry(zf, info, dest, budget, label)
        except zipfile.BadZipFile as exc:
            raise SspError(f"corrupt zip archive: {exc}", label) from None
        except OSError as exc:
            raise SspError(f"cannot extract: {exc}", label) from None


def _extract_entry(zf: zipfile.ZipFile, info: zipfile.ZipInfo, dest: Path, budget: Budget, label: str) -> None:
    rel = _check_name(info.filename, label)
    if stat.S_ISLNK(info.external_attr >> 16):
        raise SspError(f"entry {info.filename!r} is a symbolic link", label)
    target = (dest / rel).resolve()
    if dest != target and dest not in target.parents:
        raise SspError(f"entry {info.filename!r} would escape the extraction folder", label)
    if info.is_dir():
        target.mkdir(parents=True, exist_ok=True)
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    written = 0
    with zf.open(info) as src, open(target, "wb") as out:
        while chunk := src.read(_CHUNK):
            written += len(chunk)
            if written > max(info.file_size, 0):
                raise SspError(f"entry {info.filename!r} inflates beyond its declared size", label)
            budget.take(len(chunk), label, f"entry {info.filename!r}")
            out.write(chunk)


_FMI3_VARIABLE = re.compile(
    rb"<(Float32|Float64|Int8|UInt8|Int16|UInt16|Int32|UInt32|Int64|UInt64|Boolean|String|Binary|Enumeration|Clock)"
    rb"\b(?:[^>]*?/>|[^>]*>(.*?)</\1\s*>)",
    re.S,
)
_DIMENSION_START = re.compile(rb"<Dimension\b[^>]*?\bstart\s*=\s*[\"'](\d+)[\"']")


def _fmi3_elements(data: bytes, limit: int) -> int:
    """The values an FMI 3.0 model description's variables hold (an array: the product of its
    ``<Dimension start>``s), counted from the text before anything is parsed or allocated; counting
    stops past ``limit``."""
    if b"<ModelVariables" not in data or b"<ScalarVariable" in data:
        return 0
    count = 0
    for m in _FMI3_VARIABLE.finditer(data):
        n = 1
        for start in _DIMENSION_START.findall(m.group(2) or b""):
            n *= int(start)
            if n > limit:
                break
        count += n
        if count > limit:
            break
    return count


def check_model_description(data: bytes | int, label: str) -> None:
    """The limits on a ``modelDescription.xml`` (its bytes, or only its size), before it is parsed."""
    limits = current_limits()
    size = data if isinstance(data, int) else len(data)
    if size > limits.model_description_bytes:
        raise SspError(
            f"modelDescription.xml of {size:,} bytes exceeds the limit of {limits.model_description_bytes:,} "
            "(--limit model_description_bytes=...)",
            label,
        )
    if isinstance(data, int):
        return
    arrays = _fmi3_elements(data, limits.variables)
    count = data.count(b"<ScalarVariable") + arrays
    if count > limits.variables:
        raise SspError(
            f"modelDescription.xml declares {count:,} variables, over the limit of {limits.variables:,} "
            "(--limit variables=...)" + ("; each value of an FMI 3.0 array counts" if arrays else ""),
            label,
        )


@contextmanager
def extracted(archive: Path, prefix: str = "sspmaster_"):
    """Extract into a temporary folder that is removed on exit, whatever happens."""
    tmp = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        safe_extract(archive, tmp)
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
