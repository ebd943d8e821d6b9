"""The machine an FMU is built on: the building Python, the C compiler and what the binaries need.

``python_runtime`` is the Python recorded in a light FMU (its native loader starts it where the host
has none); ``compile_native`` compiles the loader (``native/ftq_loader.c``, linked with the
``LOADER_SHARED`` sources) and the pythonfmu exit fix with the system C compiler (the portable
build: ``zig cc`` for glibc 2.17, ``portable.compile_command``);
``runtime_requirements`` and ``platform_floor`` write the sentence every FMU's description carries:
what it needs to run, and the oldest Linux that loads it.
"""

from __future__ import annotations

import functools
import json
import os
import re
import subprocess
import sys
import sysconfig
from pathlib import Path

from sspmaster.cache import c_compiler  # noqa: F401 - the master's: one rule for both

from .catalog import FmuBuildError

NATIVE = Path(__file__).resolve().parent / "native"
EXITFIX = "libftq_exitfix.so"
#: a self-contained FMU's first object in a link namespace of its own: the exit fix, linked to the
#: carried libpython (``ftq_python.c``, ``open_isolated``)
NAMESPACE = "libftq_namespace.so"
#: what both loaders (``ftq_loader.c``, ``ftq_loader3.c``) link in: the Python start and the checks
LOADER_SHARED = ("ftq_python.c", "ftq_guard.c")


@functools.lru_cache(maxsize=1)
def python_runtime() -> dict:
    """The Python this build runs in, as an FMU's native loader and ``_runtime.py`` need it."""
    soname = sysconfig.get_config_var("INSTSONAME") or ""
    dirs = [sysconfig.get_config_var(v) or "" for v in ("LIBDIR", "LIBPL")]
    if sysconfig.get_config_var("MULTIARCH"):
        dirs.insert(1, os.path.join(dirs[0], sysconfig.get_config_var("MULTIARCH")))
    libpython = next((os.path.join(d, soname) for d in dirs if soname and os.path.isfile(os.path.join(d, soname))), "")
    return {
        "version": sys.version.split()[0],
        "prefix": sys.prefix,  # the environment (not sys.executable: python and python3 name one interpreter)
        "home": sys.base_prefix,
        "libpython": libpython,
        "soname": soname,
    }


def runtime_requirements(native: bool, binaries: dict[str, bytes] | None = None, carried: bool = False) -> str:
    """The sentence every FMU's description and documentation carry: what it needs to run, with no
    path of the build machine (those are in the FMU's ``resources/ftq_runtime.json``), and the
    platform floor its Linux binaries need (``platform_floor``)."""
    rt = python_runtime()
    major_minor = ".".join(rt["version"].split(".")[:2])
    for name in binaries or {}:  # the carried interpreter's version: its library's name
        found = re.fullmatch(r"resources/python/lib/libpython(\d+\.\d+)\.so[.\d]*", name)
        major_minor = found.group(1) if carried and found else major_minor
    host = "In a Python host it runs in that host's interpreter (CPython 3.10 or newer, no package needed)."
    if carried:
        how = (
            f"Self-contained: in a host with no Python the Linux binary starts the CPython {major_minor} "
            "interpreter the FMU carries (resources/python: its shared library and the standard-library modules "
            f"the FMU uses), and in a Python host older than 3.10 it starts it beside the host's. {host}"
        )
    elif native:
        how = (
            f"The Linux binary loads libpython itself when its host has no Python: {rt['soname']} of CPython "
            f"{major_minor}, where that Python was installed when the FMU was built (recorded in "
            f"resources/ftq_runtime.json; override: FTQ_FMU_LIBPYTHON). {host}"
        )
    else:
        how = f"It loads only in a process that already runs Python (built without a C compiler). {host}"
    floor = platform_floor(binaries or {})
    return f"Runtime: Linux x86_64{floor} (the FMU has no binary for another platform). {how}"


_SYMBOL_VERSION = re.compile(rb"(GLIBC|GLIBCXX|CXXABI)_([0-9]+(?:\.[0-9]+)+)")


def platform_floor(binaries: dict[str, bytes]) -> str:
    """The newest glibc, libstdc++ (GLIBCXX) and C++ ABI symbol versions the Linux binaries ask for
    (the loader, pythonfmu's binary, the carried libpython and extension modules), as
    ``" with glibc >= 2.35, GLIBCXX_3.4.30"``: the oldest system that can load the FMU."""
    newest: dict[str, tuple[int, ...]] = {}
    for name, data in binaries.items():
        linux = name.startswith(("binaries/linux64/", "binaries/x86_64-linux/", "resources/python/"))
        if not linux or not name.endswith(".so") and ".so." not in name:
            continue
        for lib, version in _SYMBOL_VERSION.findall(data):
            key, v = lib.decode(), tuple(int(x) for x in version.decode().split("."))
            newest[key] = max(newest.get(key, v), v)
    parts = []
    if "GLIBC" in newest:
        parts.append("glibc >= " + ".".join(map(str, newest["GLIBC"])))
    if "GLIBCXX" in newest:
        parts.append("libstdc++ with GLIBCXX_" + ".".join(map(str, newest["GLIBCXX"])))
    return " with " + ", ".join(parts) if parts else ""


def compile_native(
    name: str, out_dir: Path, carried: bool = False, fmi: int = 2, python=None, portable: bool = False
) -> dict[str, bytes]:
    """The FMU's Linux loader (``ftq_loader.c``; FMI 3.0: ``ftq_loader3.c``; each linked with
    ``LOADER_SHARED``) and exit fix, compiled for this Python: {file name: bytes}.

    ``carried``: the loader starts the interpreter the FMU carries (``interpreter.py``), ``python``
    (an ``interpreter.CarriedPython``; default: this one), compiled against its headers for its
    ``PyConfig``.  ``portable``: compiled with ``zig cc`` for glibc 2.17 (``portable.compile_command``;
    where zig is missing, with the system C compiler: ``build`` has said so)."""
    from . import portable as _portable
    from .interpreter import CarriedPython

    cc = (_portable.compile_command() if portable else None) or [c_compiler()]
    jobs = _native_jobs(name, carried, fmi, python or CarriedPython.building())
    out = {}
    for fname, args in jobs.items():
        target = out_dir / fname
        proc = subprocess.run([*cc, *args, "-o", str(target)], capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            raise FmuBuildError(f"compiling {fname} with {' '.join(cc)} failed:\n{proc.stderr}")
        out[fname] = target.read_bytes()
    return out


def _native_jobs(name: str, carried: bool, fmi: int, python) -> dict[str, list[str]]:
    """{file name: compiler arguments} of the loader, the exit fix and (``carried``) the namespace library."""
    import fmpy

    rt = python_runtime()
    includes = [f"-I{Path(fmpy.__file__).parent / 'c-code'}"]
    defines = {
        "FTQ_MODEL": name,
        "FTQ_LIBPYTHON": rt["libpython"],
        "FTQ_LIBPYTHON_SONAME": rt["soname"],
        "FTQ_PYTHONHOME": rt["home"],
    }
    if carried:  # nothing of this machine: the fallback after the carried interpreter is the soname
        includes.append(f"-I{python.include}")
        defines.update(FTQ_CARRIED_LIB=python.libpython.name, FTQ_CARRIED_VERSION=python.version)
        defines.update(FTQ_LIBPYTHON="", FTQ_PYTHONHOME="")
    flags = ["-shared", "-fPIC", "-O2", "-Wall", "-Wno-format-truncation"]
    jobs = {
        f"{name}.so": [
            *flags,
            *includes,
            *(f"-D{k}={json.dumps(v)}" for k, v in defines.items()),
            str(NATIVE / ("ftq_loader3.c" if fmi == 3 else "ftq_loader.c")),
            *(str(NATIVE / source) for source in LOADER_SHARED),
            "-ldl",
            "-lpthread",
        ],
        EXITFIX: [*flags, str(NATIVE / "ftq_exitfix.c")],
    }
    if carried:  # needs the carried libpython by its soname, found in the FMU's resources/python/lib
        rpath = "-Wl,-rpath,$ORIGIN/../../resources/python/lib"
        lib = str(python.libpython)
        jobs[NAMESPACE] = [*flags, str(NATIVE / "ftq_exitfix.c"), "-Wl,--no-as-needed", lib, rpath]
    return jobs
