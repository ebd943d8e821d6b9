"""The CPython an FMU carries, so that it runs in a host with no Python at all.

A self-contained FMU has, under ``resources/python/`` (the interpreter's home), of the CPython it
carries (``CarriedPython``: the building Python, or the portable build's, ``portable``):

- ``lib/libpython3.X.so.1.0``: its shared library, stripped of its symbol tables
  (``strip --strip-unneeded``; 23 MB -> 5.7 MB for 3.11 here);
- ``lib/python3.X/``: the standard-library modules the FMU's slave imports and nothing else, as
  byte code without source (``.pyc``), and the extension modules among them (``lib-dynload/``,
  stripped too) that need nothing beyond the C library (``_uuid`` needs libuuid: left out, and
  the probe runs again without it, since ``uuid`` then imports ``random`` instead).

Which modules the slave imports is measured, not listed: ``imported_modules`` runs the FMU's slave
through a whole life (instantiate, initialise, step, get and set every variable, save, serialize and
restore its state, terminate) in ``python -I -S`` with only the FMU's resources on the path, and
reads ``sys.modules`` afterwards, in the carried CPython's own ``python``.  That run is also the
proof that the FMU needs nothing outside the standard library: with ``-S`` there is no
site-packages (no numpy).

The native loader (``native/ftq_loader.c``) starts this interpreter with ``Py_InitializeFromConfig``
in an isolated configuration (no environment variables, no site, UTF-8 mode, no signal handlers,
no byte code written, the search path set to the two folders above), only where the host process
has no Python of its own; a Python host runs the FMU in its own interpreter.  The FMU's own
modules (``resources/*.py``, its core package, pythonfmu's package) are also precompiled by the
carried CPython (checked-hash ``.pyc`` in ``__pycache__``), so a start compiles nothing; its
standard library's ``.pyc`` are that CPython's too (``byte_compile``).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from dataclasses import dataclass
from pathlib import Path

from . import elf

HOME = "resources/python"  # inside the FMU
#: modules the interpreter itself may need besides what the probe sees: codecs a host's locale or a
#: file name may ask for (UTF-8 mode makes UTF-8 the default)
ALWAYS = ("encodings", "encodings.aliases", "encodings.utf_8", "encodings.ascii", "encodings.latin_1")
#: shared libraries every Linux system has: an extension module that needs another is left out
_SYSTEM_LIBRARY = re.compile(r"^(linux-vdso|libc|libm|libpthread|libdl|librt|ld-linux[-\w]*)\.so")

#: run by ``imported_modules`` as ``python -I -S -c PROBE resources module left_out fmi always``: the
#: slave's whole life
PROBE = r"""
import inspect, json, sys
resources, module, left_out = sys.argv[1], sys.argv[2], set(json.loads(sys.argv[3]))


class LeftOut:  # the modules the bundle leaves out cannot be imported here either
    @staticmethod
    def find_spec(name, path=None, target=None):
        if name in left_out:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)


sys.meta_path.insert(0, LeftOut)
sys.path.insert(0, resources)
m = __import__(module)
fmi3 = sys.argv[4] == "3"
base = "Fmi3Slave" if fmi3 else "Fmi2Slave"  # the exporter's, whatever the FMU names its package
cls = next(
    c for c in vars(m).values()
    if inspect.isclass(c) and c.__module__ == module and any(b.__name__ == base for b in c.__mro__[1:])
)
extra = {} if fmi3 else {"logger": None}
s = cls(instance_name="probe", resources=resources, visible=False, **extra)
s._get_log_queue() if hasattr(s, "_get_log_queue") else None
s.setup_experiment(0.0)
s.enter_initialization_mode()
by_type = {}
for vr, v in s.vars.items():
    by_type.setdefault(type(v).__name__, []).append(vr)
names = {"Float64": "float64", "Int32": "int32", "Real": "real", "Integer": "integer"}
getters = {k: (getattr(s, "get_" + names.get(k, k.lower())), getattr(s, "set_" + names.get(k, k.lower())))
           for k in by_type}
for kind, vrs in by_type.items():
    get, put = getters[kind]
    for vr in vrs:  # one at a time: an array is several values of one reference
        if s.vars[vr].causality.name in ("parameter", "input"):
            put([vr], get([vr]))
        else:
            get([vr])
s.exit_initialization_mode()
state = s._get_fmu_state()
s.do_step(0.0, 1e-3)
s._set_fmu_state(s._fmu_state_from_bytes(s._fmu_state_to_bytes(state)))
s.do_step(0.0, 1e-3)
s.terminate()
for name in json.loads(sys.argv[5]):  # what the interpreter itself may need (ALWAYS)
    __import__(name)
out = {}
for name, mod in sorted(sys.modules.items()):
    spec = getattr(mod, "__spec__", None)  # a frozen module (os, codecs...) has its source's __file__ too
    out[name] = getattr(mod, "__file__", None) or getattr(spec, "origin", None)
print(json.dumps(out))
"""


class BundleError(RuntimeError):
    """The interpreter cannot be bundled (the building Python has no shared library, a module is missing)."""


def libpython() -> Path | None:
    """The building Python's shared library, or None (a statically linked Python cannot be bundled)."""
    soname = sysconfig.get_config_var("INSTSONAME") or ""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED") or not soname:
        return None
    for d in (sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LIBPL")):
        if d and (Path(d) / soname).is_file():
            return Path(d) / soname
    return None


@dataclass(frozen=True)
class CarriedPython:
    """A CPython an FMU can carry: the ``python`` to probe and byte-compile with, its shared library,
    standard library and C headers (with ``pyconfig.h``)."""

    executable: Path
    libpython: Path | None
    stdlib: Path
    include: Path
    version: str  # major.minor

    @classmethod
    def building(cls) -> CarriedPython:
        """The Python this build runs in (the everyday self-contained build carries it)."""
        v = f"{sys.version_info.major}.{sys.version_info.minor}"
        paths = sysconfig.get_paths()
        return cls(Path(sys.executable), libpython(), Path(paths["stdlib"]), Path(paths["include"]), v)


def imported_modules(
    resources: Path, module: str, left_out: frozenset = frozenset(), fmi: int = 2, python: Path | None = None
) -> dict[str, str | None]:
    """{module name: origin} of everything the slave ``module`` (pythonfmu, or pythonfmu3 for
    ``fmi=3``) imports in its life (see the module doc) in ``python`` (default: this one), where the
    modules ``left_out`` cannot be imported (as in the bundle); ``ALWAYS`` too."""
    args = [str(resources), module, json.dumps(sorted(left_out)), str(fmi), json.dumps(ALWAYS)]
    proc = subprocess.run(
        [str(python or sys.executable), "-I", "-S", "-c", PROBE, *args],
        capture_output=True,
        text=True,
        env={"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "LANG": "C.UTF-8"},
        timeout=300,
    )
    if proc.returncode != 0:
        raise BundleError(
            f"the slave {module} does not run on the standard library alone (python -I -S, only the FMU's "
            f"resources on the path):\n{proc.stderr.strip()}"
        )
    return json.loads(proc.stdout.splitlines()[-1])


def _needs_only_system_libraries(path: Path) -> bool:
    ldd = shutil.which("ldd")
    if ldd is None:
        return True
    proc = subprocess.run([ldd, str(path)], capture_output=True, text=True)
    names = [Path(line.split()[0]).name for line in proc.stdout.splitlines() if line.strip()]
    return all(_SYSTEM_LIBRARY.match(n) or n == "statically" for n in names)


def _stripped(lib: Path, dest: Path) -> None:
    shutil.copyfile(lib, dest)
    strip = shutil.which("strip")
    if strip:
        subprocess.run([strip, "--strip-unneeded", str(dest)], check=True, capture_output=True)
    os.chmod(dest, 0o755)


def _modules(resources: Path, module: str, fmi: int, python: CarriedPython) -> tuple[dict[str, Path], frozenset]:
    """({module: file} of the carried standard library the slave imports, the extension modules left out)."""
    stdlib = python.stdlib.resolve()
    left_out: frozenset = frozenset()
    while True:  # leaving an extension module out may make the slave import others instead (uuid: random)
        modules = imported_modules(resources, module, left_out, fmi, python.executable)
        files = {name: Path(origin).resolve() for name, origin in modules.items() if origin and os.path.isabs(origin)}
        files = {name: path for name, path in files.items() if path.is_relative_to(stdlib)}  # not the FMU's own
        more = {n for n, p in files.items() if p.suffix == ".so" and not _needs_only_system_libraries(p)}
        if more <= left_out:
            return files, left_out
        left_out |= more


def bundle(resources: Path, module: str, fmi: int = 2, python: CarriedPython | None = None) -> dict[str, bytes]:
    """The files of the FMU's interpreter, {path inside the FMU: bytes}; precompiles ``resources`` in place.

    ``resources`` is the FMU's extracted resources folder and ``module`` its slave's module name;
    ``python`` the CPython to carry (default: the building one; the portable build's: ``portable``),
    whose library, standard library and ``python`` (the probe, the byte compiler) are used.
    """
    python = python or CarriedPython.building()
    lib = python.libpython
    if lib is None:
        raise BundleError(
            f"this Python ({python.executable}) has no shared library (libpython{python.version}.so): it cannot be "
            "carried by an FMU; build with --light, or with a Python configured --enable-shared"
        )
    stdlib = python.stdlib.resolve()
    files, left_out = _modules(resources, module, fmi, python)
    out: dict[str, bytes] = {}
    prefix = f"{HOME}/lib/python{python.version}"
    with tempfile.TemporaryDirectory(prefix="ftq_bundle_") as tmp:
        tmp = Path(tmp)
        jobs = []
        for name, path in sorted(files.items()):
            rel = path.relative_to(stdlib)
            if path.suffix == ".py":
                pyc = tmp / f"{len(jobs)}.pyc"
                jobs.append((str(path), str(pyc), f"<stdlib>/{rel}", False))
                out[f"{prefix}/{rel.with_suffix('.pyc')}"] = pyc
            elif path.suffix == ".so" and name not in left_out:
                so = tmp / path.name
                _stripped(path, so)
                # from lib/python3.X/lib-dynload/ (``rel``'s folders): the carried lib/
                up = "/".join([".."] * len(rel.parts))
                out[f"{prefix}/{rel}"] = elf.relocate(so.read_bytes(), f"$ORIGIN/{up}", str(path))
        byte_compile(python.executable, jobs)
        out = {k: v.read_bytes() if isinstance(v, Path) else v for k, v in out.items()}
        stripped = tmp / lib.name
        _stripped(lib, stripped)
        out[f"{HOME}/lib/{lib.name}"] = elf.relocate(stripped.read_bytes(), "$ORIGIN", str(lib))
    precompile(resources, python.executable)
    return out


#: run by ``byte_compile`` as ``python -I -S -c COMPILE`` with [[source, cfile, dfile, checked hash]] on
#: stdin; no cfile: the source's ``__pycache__`` file of that python
COMPILE = r"""
import json, py_compile, sys
for source, cfile, dfile, checked in json.load(sys.stdin):
    mode = py_compile.PycInvalidationMode.CHECKED_HASH if checked else None  # None: py_compile's default
    py_compile.compile(source, cfile=cfile, dfile=dfile, doraise=True, invalidation_mode=mode)
"""


def byte_compile(python: Path, jobs: list[tuple[str, str | None, str, bool]]) -> None:
    """Byte-compile (source, cfile, dfile, checked hash) with ``python``: the carried version's byte code."""
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "LANG": "C.UTF-8"}
    if os.environ.get("SOURCE_DATE_EPOCH"):  # py_compile's default mode then: checked hash
        env["SOURCE_DATE_EPOCH"] = os.environ["SOURCE_DATE_EPOCH"]
    proc = subprocess.run(
        [str(python), "-I", "-S", "-c", COMPILE],
        input=json.dumps(jobs),
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    if proc.returncode != 0:
        raise BundleError(f"byte-compiling with {python} failed:\n{proc.stderr.strip()}")


def precompile(resources: Path, python: Path | None = None) -> None:
    """Byte-compile the FMU's own Python files for the carried version (``python``, default this one;
    checked hash: an edit is seen)."""
    jobs = [(str(py), None, str(py.relative_to(resources)), True) for py in sorted(resources.rglob("*.py"))]
    byte_compile(python or Path(sys.executable), jobs)
