"""Build the ftq-fmu FMUs: what is stale, in which order, and the command line.

``build`` finds the FMUs (``catalog``: one per slave script), rebuilds the ones whose sources changed
(a built FMU carries the SHA-256 of its sources, start values and building Python in
``resources/ftq_build_hash.txt``), packages them in a child process (``vendoring``), finishes them
(``model_description``: start values, GUID, native loader from ``toolchain``, carried interpreter,
documentation) and refuses any that ``fmpy.validate_fmu`` finds a problem in.  FMUs are made in a
private folder and moved into place one by one, atomically, under a lock: concurrent first runs
build once.

Where the FMUs go: ``<fmus>/`` (FMI 2.0) and ``<fmus>/fmi3/`` (FMI 3.0), ``<fmus>`` as
``paths.fmu_dir`` says; the portable build (``portable=True``, ``--portable``: binaries for glibc
2.17, a carried CPython built for it, see ``portable``) goes to ``<fmus>/portable/`` and
``<fmus>/portable/fmi3/``, and its source hash names the portable recipe, so the two kinds never
pass for one another.

Command line: ``python -m ftq_fmu.fmu.build [--dest DIR] [--force] [--light | --portable] [--fmi 3] [NAME ...]``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from ..paths import build_lock, fmu_dir
from .catalog import SLAVES, SPECS, FmuBuildError, FmuSpec, paper_set, paper_sets, paper_values  # noqa: F401 - API
from .model_description import finish, read_start_values, set_start_values, validate  # noqa: F401 - API
from .toolchain import NATIVE, c_compiler, compile_native, python_runtime
from .vendoring import HASH_FILE, carried_files, core_files, package, vendored_files  # noqa: F401 - API

HERE = Path(__file__).resolve().parent


def _sources(spec: FmuSpec, fmi: int = 2) -> list[Path]:
    here = [HERE / name for name in ("build.py", "vendoring.py", "toolchain.py", "model_description.py")]
    fixed = [SLAVES / spec.script, *here, HERE / "documentation.py", HERE / "interpreter.py", HERE / "portable.py"]
    return [*fixed, *vendored_files(fmi).values(), *sorted(NATIVE.glob("*.[ch]"))]


def _exporter(fmi: int, portable: bool = False) -> str:
    """The exporter a build packages with: pythonfmu3, or pythonfmu (the portable build's: ``PYTHONFMU``)."""
    if fmi == 3:
        import pythonfmu3

        return f"pythonfmu3 {pythonfmu3.__version__}"
    if portable:
        from .portable import PYTHONFMU

        return f"pythonfmu {PYTHONFMU['version']}"
    import pythonfmu

    return f"pythonfmu {pythonfmu.__version__}"


def source_hash(spec: FmuSpec, light: bool = False, fmi: int = 2, portable: bool = False) -> str:
    """What a built FMU depends on: its sources, its start values, the exporter (pythonfmu or
    pythonfmu3), the building Python and whether it carries that Python (``light``: it does not),
    or (``portable``) the portable build's recipe (``portable.recipe``: its CPython, glibc and zig)."""
    from . import portable as _portable

    h = hashlib.sha256()
    runtime = json.dumps(python_runtime(), sort_keys=True)
    h.update(f"{_exporter(fmi, portable)}\n{spec}\n{runtime}\nlight={light}\nfmi={fmi}\n".encode())
    if portable:
        h.update(f"portable={_portable.recipe()}\n".encode())
    for p in [*_sources(spec, fmi), *filter(None, [paper_set(spec.name)])]:
        h.update(p.name.encode())
        h.update(p.read_bytes() if p.is_file() else b"missing")
    return h.hexdigest()


def built_hash(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as zf:
            return zf.read(f"resources/{HASH_FILE}").decode().strip()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None


def default_fmu_dir() -> Path:
    """``$FTQ_FMU_DIR``, else the checkout's ``fmus/``, else the per-user cache (paths.fmu_dir)."""
    return fmu_dir()


def carries_interpreter(light: bool = False) -> bool:
    """Whether a build here makes self-contained FMUs: not ``light``, a C compiler for the loader, and a
    building Python with a shared library to carry."""
    from . import interpreter

    return not light and c_compiler() is not None and interpreter.libpython() is not None


FMI_VERSIONS = (2, 3)


def default_dest(fmi: int = 2, portable: bool = False) -> Path:
    """Where ``build`` puts FMUs: ``<fmus>/``, ``<fmus>/fmi3/``, ``<fmus>/portable/``, ``<fmus>/portable/fmi3/``."""
    root = default_fmu_dir() / "portable" if portable else default_fmu_dir()
    return root / "fmi3" if fmi == 3 else root


def build(
    names=None,
    dest: Path | None = None,
    force: bool = False,
    quiet: bool = False,
    light: bool | None = None,
    fmi: int = 2,
    portable: bool = False,
) -> list[Path]:
    """Build (in a child process) the named FMUs, or all, that are missing or stale; finish and validate them.

    ``light``: True builds FMUs that use an installed Python, False self-contained ones (they carry
    their interpreter, where this machine can make them), None (the default, as every run asks)
    keeps current FMUs of either kind and builds missing or stale ones self-contained.  ``fmi=3``
    builds the FMI 3.0 FMUs (pythonfmu3, ``native/ftq_loader3.c``) into ``<fmus>/fmi3/``.
    ``portable``: self-contained FMUs for glibc 2.17 (``portable``) into ``<fmus>/portable/``; where
    zig is missing, says so on stderr and builds the everyday FMUs."""
    from . import portable as _portable

    if fmi not in FMI_VERSIONS:
        raise FmuBuildError(f"FMI version {fmi!r}: this project builds FMI {' and '.join(map(str, FMI_VERSIONS))}")
    if portable and _portable.zig() is None:  # the everyday build, as the line says
        print(_portable.NO_ZIG, file=sys.stderr)
        portable = False
    if portable and (light or c_compiler() is None):
        raise FmuBuildError("a portable FMU carries its interpreter: it cannot be light, and needs a C compiler")
    light = False if portable else light
    can_carry = portable or carries_interpreter()
    kinds = ({True, False} if can_carry else {True}) if light is None else {bool(light) or not can_carry}
    light = bool(light) or not can_carry
    dest = Path(dest or default_dest(fmi, portable))
    names = list(names or SPECS)
    unknown = [n for n in names if n not in SPECS]
    if unknown:
        raise FmuBuildError(f"unknown FMU name(s) {unknown}; known: {sorted(SPECS)}")
    current = {n: {source_hash(SPECS[n], k, fmi, portable) for k in kinds} for n in names}

    def stale() -> list[str]:
        return [n for n in names if force or built_hash(dest / SPECS[n].filename) not in current[n]]

    if stale():  # current FMUs are used where they are, also in a folder that cannot be written
        if portable:  # its CPython first, outside the FMU folder's lock (a few minutes, once per machine)
            _portable.carried_python(quiet)
        with contextlib.ExitStack() as held:
            try:  # only the folder's own errors are "cannot be written": a build's are its own
                dest.mkdir(parents=True, exist_ok=True)
                held.enter_context(build_lock(dest))  # concurrent first runs: one builds, the others wait
            except OSError as exc:
                raise FmuBuildError(
                    f"the FMUs must be built, and their folder {dest} cannot be written ({exc.strerror or exc}); "
                    "set FTQ_FMU_DIR to a folder that can"
                ) from None
            todo = stale()  # and then find the FMUs current
            if todo:
                _build_into(dest, todo, quiet, light, fmi, portable)
    return [dest / SPECS[n].filename for n in names]


def _build_into(dest: Path, stale: list[str], quiet: bool, light: bool, fmi: int = 2, portable: bool = False) -> None:
    """Build, finish and validate in a private folder, then move each FMU into ``dest`` atomically."""
    from . import portable as _portable

    if not quiet:
        kind = "portable (glibc 2.17)" if portable else "light" if light else "self-contained"
        print(f"building {kind} FMI {fmi}.0 FMUs {', '.join(stale)} into {dest}", file=sys.stderr)
    if c_compiler() is None:
        print(
            "warning: no C compiler (cc): the FMUs get no native loader and load only in Python hosts", file=sys.stderr
        )
    python = _portable.carried_python(quiet) if portable else None
    with tempfile.TemporaryDirectory(prefix=".ftq_build_", dir=dest) as tmp:
        tmp = Path(tmp)
        cmd = [sys.executable, "-m", "ftq_fmu.fmu.build", "--child", "--dest", str(tmp), *stale]
        cmd += (["--light"] if light else []) + (["--portable"] if portable else []) + ["--fmi", str(fmi)]
        env = None
        if portable and fmi == 2:  # the child packages with pythonfmu 0.6.6 (its binary's lower floor)
            path = [str(_portable.pythonfmu_path(quiet)), os.environ.get("PYTHONPATH", "")]
            env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, path))}
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            raise FmuBuildError(f"building {stale} failed:\n{proc.stdout}\n{proc.stderr}")
        for n in stale:
            path = tmp / SPECS[n].filename
            native = None
            if c_compiler():
                native = compile_native(n, tmp, carried=not light, fmi=fmi, python=python, portable=portable)
            carried = None if light else carried_files(path, SPECS[n], fmi, python)
            label = f"{paper_sets()[n] or 'defaults'} -> {SPECS[n].filename}"
            finish(path, paper_values(n), native, label, carried)
            problems = validate(path)
            if problems:
                raise FmuBuildError(f"{SPECS[n].filename} does not validate: {problems}")
            os.replace(path, dest / SPECS[n].filename)


ensure_fmus = build


def main(argv=None) -> int:
    from ..options import TOOL_EXIT_CODES

    ap = argparse.ArgumentParser(
        prog="python -m ftq_fmu.fmu.build",
        epilog=TOOL_EXIT_CODES,
        description="Build the ftq-fmu FMUs (pythonfmu) and validate them (fmpy).",
    )
    ap.add_argument("names", nargs="*", help=f"FMUs to build (default all: {', '.join(SPECS)})")
    ap.add_argument("--dest", type=Path, default=None, help="output folder (default: %(default)s)")
    ap.add_argument("--force", action="store_true", help="rebuild even if up to date")
    ap.add_argument(
        "--light",
        action="store_true",
        help="FMUs that use an installed Python where the host has none, instead of carrying their own (~0.3 MB, "
        "not ~2.5 MB)",
    )
    ap.add_argument(
        "--fmi",
        type=int,
        choices=FMI_VERSIONS,
        default=2,
        help="FMI version: 2 (default; fmus/) or 3 (pythonfmu3; fmus/fmi3/)",
    )
    ap.add_argument(
        "--portable",
        action="store_true",
        help="self-contained FMUs whose loader and carried CPython need glibc 2.17 at most (fmus/portable/, "
        "fmus/portable/fmi3/): compiled with zig, the CPython built once (a few minutes; cached); FMI 3.0 ones "
        "need glibc >= 2.17, FMI 2.0 ones what pythonfmu's binary needs; needs the [portable] extra (ziglang)",
    )
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        for n in a.names:
            package(SPECS[n], a.dest, source_hash(SPECS[n], a.light, a.fmi, a.portable), python_runtime(), a.fmi)
        return 0
    try:
        for path in build(a.names, a.dest, a.force, light=a.light, fmi=a.fmi, portable=a.portable):
            print(path)
    except FmuBuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
