"""Safe extraction of SSP archives (and the FMUs inside them).

Refused: entries with absolute paths, drive letters, backslashes or ``..`` components (zip-slip),
symbolic links, more than ``MAX_ENTRIES`` entries, an entry larger than ``MAX_ENTRY_BYTES`` or a total
above ``MAX_TOTAL_BYTES`` (counted while decompressing, not trusted from the header), and entries
whose compression ratio exceeds ``MAX_RATIO`` (zip bombs).
"""

from __future__ import annotations

import shutil
import stat
import tempfile
import zipfile
from contextlib import contextmanager
from pathlib import Path, PurePosixPath

from ..errors import SspError

MAX_ENTRIES = 10_000
MAX_ENTRY_BYTES = 512 * 1024 * 1024
MAX_TOTAL_BYTES = 2 * 1024 * 1024 * 1024
MAX_RATIO = 200
_CHUNK = 1 << 20


def _check_name(name: str, label: str) -> PurePosixPath:
    if "\\" in name or name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        raise SspError(f"unsafe entry name {name!r} (absolute path or backslash)", label)
    p = PurePosixPath(name)
    if any(part == ".." for part in p.parts):
        raise SspError(f"unsafe entry name {name!r} would escape the extraction folder", label)
    return p


def safe_extract(archive: Path, dest: Path, label: str | None = None) -> None:
    """Extract ``archive`` into ``dest`` or raise SspError without writing outside ``dest``."""
    label = label or str(archive)
    if not zipfile.is_zipfile(archive):
        raise SspError("not a zip archive", label)
    dest = dest.resolve()
    total = 0
    try:
        with zipfile.ZipFile(archive) as zf:
            infos = zf.infolist()
            if len(infos) > MAX_ENTRIES:
                raise SspError(f"{len(infos)} entries exceed the limit of {MAX_ENTRIES}", label)
            for info in infos:
                rel = _check_name(info.filename, label)
                if stat.S_ISLNK(info.external_attr >> 16):
                    raise SspError(f"entry {info.filename!r} is a symbolic link", label)
                target = (dest / rel).resolve()
                if dest != target and dest not in target.parents:
                    raise SspError(f"entry {info.filename!r} would escape the extraction folder", label)
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                if info.file_size > MAX_ENTRY_BYTES:
                    raise SspError(f"entry {info.filename!r} of {info.file_size} bytes is too large", label)
                if info.compress_size and info.file_size / info.compress_size > MAX_RATIO and info.file_size > _CHUNK:
                    raise SspError(f"entry {info.filename!r} has a suspicious compression ratio (zip bomb?)", label)
                target.parent.mkdir(parents=True, exist_ok=True)
                written = 0
                with zf.open(info) as src, open(target, "wb") as out:
                    while chunk := src.read(_CHUNK):
                        written += len(chunk)
                        total += len(chunk)
                        if written > max(info.file_size, 0) or written > MAX_ENTRY_BYTES or total > MAX_TOTAL_BYTES:
                            raise SspError(f"entry {info.filename!r} inflates beyond its declared size", label)
                        out.write(chunk)
    except zipfile.BadZipFile as exc:
        raise SspError(f"corrupt zip archive: {exc}", label) from None
    except OSError as exc:
        raise SspError(f"cannot extract: {exc}", label) from None


@contextmanager
def extracted(archive: Path, prefix: str = "ftq_"):
    """Extract into a temporary folder that is removed on exit, whatever happens."""
    tmp = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        safe_extract(archive, tmp)
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
