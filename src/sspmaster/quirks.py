"""Host quirks: where this master treats the FMUs of one exporter differently, all in one place.

A quirk is chosen by the exporter (the model description's ``generationTool``) and says what goes
wrong and what the master does about it; ``quirks_for(md)`` gives a ``Quirks`` for any FMU (none
for an exporter with no known quirk).  The simulator (``simulator.py``) asks it before it loads a
binary and before it frees an instance; nothing else in the master knows an exporter.

pythonfmu 0.6.6 and 0.7.0 (``generationTool`` "PythonFMU ..."):

1. **Exit-time use-after-free**: its binary frees its interpreter state twice at process exit (a
   C++ static destructor, then an ELF destructor); glibc may abort the host at exit ("corrupted
   double-linked list", measured once in CI; valgrind sees it every time).  The fix is a no-op
   for that destructor, loaded with RTLD_GLOBAL before the binary (``native/pythonfmu_exitfix.c``,
   compiled once into the master's cache, ``cache.py``).  Without it (no C compiler), the run is
   the same and only the exit is at risk.
2. **freeInstance before initialisation**: freeing an instance that never left instantiation,
   while another pythonfmu FMU is loaded, crashes in ``PySlaveInstance::clearLogBuffer``
   (measured); such an instance is left to the process exit.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Quirks:
    exporter: str = ""
    #: load the exit-time fix before the FMU's binary
    exit_fix: bool = False
    #: fmi2FreeInstance is safe on an instance that never left instantiation
    free_before_initialization: bool = True

    def before_load(self) -> None:
        if self.exit_fix:
            load_exit_fix()


NONE = Quirks()
PYTHONFMU = Quirks("pythonfmu", exit_fix=True, free_before_initialization=False)


_LOADED: list = []


def load_exit_fix() -> bool:
    """Load pythonfmu's exit-time fix (``native/pythonfmu_exitfix.c``, compiled once into the
    master's cache) with RTLD_GLOBAL, once; False where it cannot be had (no C compiler)."""
    import ctypes

    from .cache import cache_dir, cached_library

    if _LOADED:
        return True
    lib = cached_library(Path(__file__).resolve().parent / "native" / "pythonfmu_exitfix.c", cache_dir() / "native")
    if lib is None:
        return False
    _LOADED.append(ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL))
    return True


def quirks_for(md) -> Quirks:
    """The quirks of the FMU described by ``md`` (a fmpy model description)."""
    return PYTHONFMU if (md.generationTool or "").startswith("PythonFMU") else NONE  # pythonfmu3's too
