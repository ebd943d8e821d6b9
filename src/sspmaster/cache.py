"""The master's per-user cache (its compiled C step, the pythonfmu exit fix), and a build lock.

``cache_dir()`` is ``$SSPMASTER_CACHE_DIR``, else ``$XDG_CACHE_HOME/sspmaster`` (``~/.cache/sspmaster``),
in a folder per version and Python environment.  ``cached_library`` compiles a C file there once
(under ``build_lock``, so concurrent first runs wait for one another) with the system C compiler.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

#: cache folders found unwritable in this process (warned about once)
_UNWRITABLE: set[Path] = set()


def cache_dir() -> Path:
    """The per-user cache of this master's version and Python environment."""
    from . import __version__

    base = os.environ.get("SSPMASTER_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "sspmaster"
    )
    env = hashlib.sha256(sys.prefix.encode()).hexdigest()[:8]  # one cache per environment
    return Path(base) / f"{__version__}-py{sys.version_info[0]}{sys.version_info[1]}-{env}"


@contextmanager
def build_lock(folder: Path, name: str = ".build.lock"):
    """An exclusive lock on the file ``name`` in ``folder`` (both made if needed), held while the
    block builds into the folder: concurrent first runs wait for one another."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / name, "a+b") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def c_compiler() -> str | None:
    """``$CC``, else ``cc`` or ``gcc`` on the PATH (Linux only: what the master compiles uses dlopen)."""
    if not sys.platform.startswith("linux"):
        return None
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def cached_library(source: Path, folder: Path, build: bool = True, flags: tuple[str, ...] = ()) -> Path | None:
    """The shared library compiled from the C file ``source`` (with ``flags``) in ``folder``,
    ``lib<stem>-<hash of source and flags>.so``, compiled once under ``build_lock``; ``build=False``
    only finds it.  None where it is not there and cannot be made (no C compiler, a compile error,
    a folder that cannot be written: said once per folder)."""
    tag = hashlib.sha256(source.read_bytes() + " ".join(flags).encode()).hexdigest()[:12]
    lib = folder / f"lib{source.stem}-{tag}.so"
    if not build or lib.is_file():
        return lib if lib.is_file() else None
    cc = c_compiler()
    if cc is None:
        return None
    try:
        with build_lock(folder):
            if not lib.is_file():
                fd, tmp = tempfile.mkstemp(suffix=".so", dir=folder)
                os.close(fd)
                cmd = [cc, "-shared", "-fPIC", "-O2", *flags, str(source), "-o", tmp]
                proc = subprocess.run(cmd, capture_output=True)
                if proc.returncode != 0:
                    os.unlink(tmp)
                    return None
                os.replace(tmp, lib)
    except OSError as exc:  # a cache that cannot be written: what it would hold is an optimisation
        if folder not in _UNWRITABLE:
            _UNWRITABLE.add(folder)
            print(
                f"warning: the cache folder {folder} cannot be written ({exc.strerror or exc}); "
                f"going on without {lib.name.split('-')[0]}",
                file=sys.stderr,
            )
        return None
    return lib
