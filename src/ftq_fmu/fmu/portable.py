"""The portable build: FMUs whose Linux binaries ask for nothing newer than glibc 2.17.

``python -m ftq_fmu.fmu.build --portable`` (needs the ``[portable]`` extra: PyPI's ``ziglang``)
builds self-contained FMUs into ``<fmus>/portable/`` (FMI 3.0: ``<fmus>/portable/fmi3/``):

- the loaders, the exit fix and the namespace library are compiled with ``zig cc -target
  x86_64-linux-gnu.2.17`` (``compile_command``), which links against stubs of that glibc;
- the carried CPython is built once from CPython's source with the same compiler
  (``carried_python``) and cached in the user cache (``paths.cache_root()/portable``).  The
  source is Debian bookworm's ``python3.11`` orig tarball (``SOURCE``, its SHA-256 as bookworm's
  Sources index states it).  Only the interpreter is built (``make`` of libpython and
  ``Programs/python.o``: no tests, no PGO or LTO, ``-O2``); the extension modules an FMU's slave
  imports are compiled into libpython (``STATIC_MODULES``, as ``Modules/Setup.local``), so the
  carried library needs only libc, libm, libdl and libpthread.  The build's ``python`` (linked
  to find its library in ``../lib``), its ``Lib/`` and its headers (with the generated
  ``pyconfig.h``) are what ``interpreter.bundle`` carries, probes with and byte-compiles with:
  one CPython source for all of it.

Building CPython takes a few minutes once (zig builds its glibc stubs on first use too); later
builds find it in the cache.  Where zig is missing, ``build`` says so in one line on stderr
(``NO_ZIG``) and makes the everyday FMUs instead (the system C compiler, the building Python).
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
import urllib.request
import zipfile
from pathlib import Path

from ..paths import build_lock, cache_root
from .catalog import FmuBuildError
from .interpreter import CarriedPython

GLIBC = "2.17"
TARGET = f"x86_64-linux-gnu.{GLIBC}"
#: Debian bookworm's source of python3.11 (pool/main/p/python3.11), size and SHA-256 from its Sources index
SOURCE = {
    "url": "http://deb.debian.org/debian/pool/main/p/python3.11/python3.11_3.11.2.orig.tar.gz",
    "size": 26437858,
    "sha256": "2411c74bda5bbcfcddaf4531f66d1adc73f247f529aee981b029513aefdbf849",
    "folder": "Python-3.11.2",
}
VERSION = "3.11"
#: extension modules compiled into the carried libpython: those the slaves import (measured by
#: ``interpreter.imported_modules``) and the few that those may import on another path
STATIC_MODULES = {
    "math": "mathmodule.c",
    "_datetime": "_datetimemodule.c",
    "_json": "_json.c",
    "_opcode": "_opcode.c",
    "_struct": "_struct.c",
    "_typing": "_typingmodule.c",
    "_random": "_randommodule.c",
    "_bisect": "_bisectmodule.c",
    "_heapq": "_heapqmodule.c",
    "_sha512": "sha512module.c",
    "_contextvars": "_contextvarsmodule.c",
    "pyexpat": "pyexpat.c",
    "_elementtree": "_elementtree.c",
}
CONFIGURE = [
    "--enable-shared",
    "--without-ensurepip",
    "--disable-test-modules",
    "--with-system-expat=no",
    "--without-static-libpython",
    "--with-pkg-config=no",  # nothing of this machine: zig's headers and stubs alone
    # no os.openpty/os.forkpty/os.login_tty (no libutil; not their /dev/ptmx fallback, which needs STREAMS)
    *(f"ac_cv_{k}{f}=no" for k in ("func_", "lib_util_", "lib_bsd_") for f in ("openpty", "forkpty")),
    "ac_cv_search_login_tty=no",
    "ac_cv_file__dev_ptmx=no",
    "ac_cv_file__dev_ptc=no",
]
#: no sanitizer (zig's default for unoptimised code), CPython's -fwrapv, -O2
CFLAGS = "-O2 -Wno-date-time"  # zig makes __DATE__ (getbuildinfo.c) an error
OPT = "-DNDEBUG -fwrapv -O2"


@functools.lru_cache(maxsize=1)
def zig() -> Path | None:
    """The zig compiler of PyPI's ``ziglang`` package, or None where it is not installed."""
    try:
        import ziglang
    except ImportError:
        return None
    exe = Path(ziglang.__file__).parent / "zig"
    return exe if exe.is_file() else None


@functools.lru_cache(maxsize=1)
def zig_version() -> str:
    exe = zig()
    if exe is None:
        return ""
    return subprocess.run([str(exe), "version"], capture_output=True, text=True, timeout=60).stdout.strip()


#: the pythonfmu the portable FMI 2.0 build packages with: 0.6.6, the newest release whose binary
#: (GCC 9.4, Ubuntu 20.04) needs glibc 2.14 and GLIBCXX_3.4.22 (0.6.7 and newer: 2.32 and 3.4.30);
#: its wheel from PyPI, the SHA-256 PyPI states for it
PYTHONFMU = {
    "version": "0.6.6",
    "wheel": "pythonfmu-0.6.6-py3-none-any.whl",
    "sha256": "32b0f5384002aea8dc24ee55e85f9f2916436158edfbf7bdba4f503c2d5f90bf",
}


def pythonfmu_path(quiet: bool = False) -> Path:
    """A folder holding pythonfmu ``PYTHONFMU`` (put first on the packaging child's path), made once in
    the user cache from its wheel (``pip download``, checked against its SHA-256)."""
    folder = cache_root() / "portable" / f"pythonfmu-{PYTHONFMU['version']}"
    if (folder / "pythonfmu" / "__init__.py").is_file():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    with build_lock(folder.parent), tempfile.TemporaryDirectory(dir=folder.parent) as tmp:
        if (folder / "pythonfmu" / "__init__.py").is_file():
            return folder
        _say(quiet, f"downloading pythonfmu {PYTHONFMU['version']} (pip download)")
        cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "-d", tmp]
        proc = subprocess.run([*cmd, f"pythonfmu=={PYTHONFMU['version']}"], capture_output=True, text=True, timeout=600)
        wheel = Path(tmp) / PYTHONFMU["wheel"]
        if proc.returncode != 0 or not wheel.is_file():
            raise FmuBuildError(f"pythonfmu {PYTHONFMU['version']} cannot be downloaded: {proc.stderr.strip()[-500:]}")
        if _sha256(wheel) != PYTHONFMU["sha256"]:
            raise FmuBuildError(f"{PYTHONFMU['wheel']}: its SHA-256 is not {PYTHONFMU['sha256']}")
        unpacked = Path(tmp) / "unpacked"
        with zipfile.ZipFile(wheel) as zf:
            zf.extractall(unpacked, [n for n in zf.namelist() if n.startswith("pythonfmu/")])
        os.replace(unpacked, folder)
    return folder


#: raised whenever ``_build`` or ``_install`` change what they make (the rest of the recipe is data below)
RECIPE_VERSION = "recipe 2"


def recipe() -> str:
    """What the carried CPython and the loaders are built from: a build with another is another build."""
    modules = sorted(STATIC_MODULES.items())
    parts = [RECIPE_VERSION, SOURCE["sha256"], TARGET, f"zig {zig_version()}", modules, CONFIGURE, CFLAGS, OPT]
    return " ".join(map(str, [*parts, WRAPPER]))


NO_ZIG = (
    "warning: no zig (pip install 'ftq-fmu[portable]'): the portable build is not possible here; the everyday "
    "build instead (the system C compiler and this Python: this machine's glibc)"
)


def compile_command() -> list[str] | None:
    """The C compiler for the portable binaries (``zig cc`` for glibc 2.17), or None (no zig)."""
    exe = zig()
    return [str(exe), "cc", "-target", TARGET, "-fno-sanitize=undefined"] if exe else None


def _folder() -> Path:
    tag = hashlib.sha256(recipe().encode()).hexdigest()[:12]
    return cache_root() / "portable" / f"cpython-{SOURCE['folder'].split('-')[1]}-glibc{GLIBC}-{tag}"


def _installed(prefix: Path) -> CarriedPython:
    return CarriedPython(
        prefix / "bin" / f"python{VERSION}",
        prefix / "lib" / f"libpython{VERSION}.so.1.0",
        prefix / "lib" / f"python{VERSION}",
        prefix / "include" / f"python{VERSION}",
        VERSION,
    )


def carried_python(quiet: bool = False) -> CarriedPython:
    """The CPython the portable FMUs carry, built once into the user cache (under its lock)."""
    if zig() is None:
        raise FmuBuildError("the portable build needs zig: pip install 'ftq-fmu[portable]' (PyPI's ziglang)")
    folder = _folder()
    done = _installed(folder / "prefix")
    if (folder / "done").is_file():
        return done
    folder.mkdir(parents=True, exist_ok=True)
    with build_lock(folder):
        if not (folder / "done").is_file():
            _build(folder, quiet)
            (folder / "done").write_text(recipe() + "\n")
    return done


_STARTED = time.monotonic()


def _say(quiet: bool, text: str) -> None:
    if not quiet:  # with the time since this module was loaded: what each step took
        print(f"portable CPython [{time.monotonic() - _STARTED:4.0f} s]: {text}", file=sys.stderr, flush=True)


def _source(folder: Path, quiet: bool) -> Path:
    """CPython's source tarball, downloaded once and checked against ``SOURCE``."""
    tarball = folder.parent / Path(SOURCE["url"]).name
    if not tarball.is_file() or _sha256(tarball) != SOURCE["sha256"]:
        _say(quiet, f"downloading {SOURCE['url']}")
        fd, name = tempfile.mkstemp(prefix=".source-", dir=tarball.parent)  # private: builds of two recipes
        partial = Path(name)
        try:
            with urllib.request.urlopen(SOURCE["url"], timeout=120) as response, os.fdopen(fd, "wb") as out:
                shutil.copyfileobj(response, out)
            if _sha256(partial) != SOURCE["sha256"]:
                raise FmuBuildError(f"{SOURCE['url']}: its SHA-256 is not {SOURCE['sha256']}")
            os.replace(partial, tarball)
        except OSError as exc:
            raise FmuBuildError(f"the portable CPython's source {SOURCE['url']} cannot be fetched: {exc}") from exc
        finally:
            partial.unlink(missing_ok=True)
    return tarball


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()  # the source tarball: about 25 MB


def _run(cmd: list[str], cwd: Path, log: Path, what: str) -> None:
    with open(log, "a") as out:
        out.write(f"\n$ {' '.join(cmd)}\n")
        out.flush()
        proc = subprocess.run(cmd, cwd=cwd, stdout=out, stderr=subprocess.STDOUT, timeout=3600)
    if proc.returncode != 0:
        tail = "".join(log.read_text(errors="replace").splitlines(keepends=True)[-30:])
        raise FmuBuildError(f"building the portable CPython: {what} failed (log: {log}):\n{tail}")


def _build(folder: Path, quiet: bool) -> None:
    """Extract, configure, make and install the parts an FMU carries into ``folder/prefix``."""
    started = time.monotonic()
    tarball = _source(folder, quiet)
    for old in ("src", "build", "prefix"):
        shutil.rmtree(folder / old, ignore_errors=True)
    _say(quiet, f"extracting {tarball.name}")
    with tarfile.open(tarball) as tf:
        safe = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}  # Python 3.10.12 and newer
        tf.extractall(folder / "src", **safe)
    src, build, log = folder / "src" / SOURCE["folder"], folder / "build", folder / "build.log"
    (build / "Modules").mkdir(parents=True)
    lines = [f"{name} {source}" for name, source in STATIC_MODULES.items()]
    (build / "Modules" / "Setup.local").write_text("*static*\n" + "\n".join(lines) + "\n")
    cc = _wrapper(folder / "zcc")
    env_args = [f"CC={cc}", f"CFLAGS={CFLAGS}", f"OPT={OPT}"]
    _say(quiet, f"configuring for {TARGET} with zig {zig_version()} (a minute or two; log: {log})")
    _run([str(src / "configure"), *CONFIGURE, *env_args], build, log, "configure")
    _say(quiet, f"compiling the interpreter (make -j{_jobs()}: libpython and python.o; a few minutes)")
    _run(["make", f"-j{_jobs()}", f"libpython{VERSION}.so", "Programs/python.o"], build, log, "make")
    _install(src, build, folder / "prefix", cc, log)
    for done in (folder / "src", build):  # 150 MB that no FMU needs
        shutil.rmtree(done)
    _say(quiet, f"done in {time.monotonic() - started:.0f} s: {folder / 'prefix'}")


#: ``zig cc`` as CPython's build calls its compiler: the link flag ``-Wl,-h<soname>`` as zig spells it
WRAPPER = """#!/bin/sh
for a in "$@"; do
  shift
  case "$a" in -Wl,-h*) a="-Wl,-soname,${a#-Wl,-h}";; esac
  set -- "$@" "$a"
done
exec COMMAND "$@"
"""


def _wrapper(path: Path) -> Path:
    path.write_text(WRAPPER.replace("COMMAND", " ".join(compile_command() or [])))
    path.chmod(0o755)
    return path


def _jobs() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


def _install(src: Path, build: Path, prefix: Path, cc: Path, log: Path) -> None:
    """The minimal install: the library, the standard library's sources, the headers and a ``python``
    linked to find the library in ``../lib``."""
    lib = prefix / "lib"
    lib.mkdir(parents=True)
    shutil.copy2(build / f"libpython{VERSION}.so.1.0", lib)
    ignore = shutil.ignore_patterns("test", "tests", "idle_test", "__pycache__", "*.exe")
    shutil.copytree(src / "Lib", lib / f"python{VERSION}", ignore=ignore)
    (lib / f"python{VERSION}" / "lib-dynload").mkdir(exist_ok=True)
    include = prefix / "include" / f"python{VERSION}"
    shutil.copytree(src / "Include", include)
    shutil.copy2(build / "pyconfig.h", include)
    (prefix / "bin").mkdir()
    os.symlink(f"libpython{VERSION}.so.1.0", lib / f"libpython{VERSION}.so")
    link = [str(cc), "-o", str(prefix / "bin" / f"python{VERSION}"), str(build / "Programs" / "python.o")]
    link += [f"-L{lib}", f"-lpython{VERSION}", "-Wl,-rpath,$ORIGIN/../lib", "-ldl", "-lpthread", "-lm"]
    _run(link, build, log, "linking python")
