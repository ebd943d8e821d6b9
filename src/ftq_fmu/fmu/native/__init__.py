"""Native helpers of the FMUs: the loader (``ftq_loader.c``) and the pythonfmu exit fix
(``ftq_exitfix.c``), compiled with the system C compiler.

``exitfix_library`` is for hosts: a Python process that loads any pythonfmu 0.7.0 FMU (ours carry
the fix in their loader, other people's do not) can abort at exit with "corrupted double-linked
list" (measured: the master running a plain pythonfmu test FMU, then matplotlib).  The FMU build
compiles the fix once into the user cache; the master loads it from there with RTLD_GLOBAL before
the first such FMU (``ftq_fmu.cosim.quirks``), which binds that FMU's destructor to the no-op.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def exitfix_library(build: bool = True) -> Path | None:
    """``libftq_exitfix.so`` for this machine in the user cache, compiled there once (by the FMU
    build); ``build=False`` (the master) only finds it.  None without it (or without cc)."""
    return cached_library(HERE / "ftq_exitfix.c", build)


def cached_library(source: Path, build: bool = True, flags: tuple[str, ...] = ()) -> Path | None:
    """The shared library compiled from the C file ``source`` (with ``flags``) in the user cache,
    ``<cache>/native/lib<stem>-<hash of source and flags>.so``, compiled once under a lock;
    ``build=False`` only finds it.  None where it is not there and cannot be compiled (no cc)."""
    from ...paths import build_lock, cache_dir
    from ..toolchain import c_compiler

    tag = hashlib.sha256(source.read_bytes() + " ".join(flags).encode()).hexdigest()[:12]
    folder = cache_dir() / "native"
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


#: cache folders found unwritable in this process (warned about once)
_UNWRITABLE: set = set()
