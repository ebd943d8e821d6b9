"""Build the ftq-fmu FMUs with pythonfmu.

Each FMU is built from its slave script in ``slaves/`` plus a private copy of the numerical core
(``ftq_fmu/core``) and the adapter base, bundled as the package ``ftqcore_<fmu>``: a built FMU
needs only Python and numpy, and two FMUs never share a module name.  The build runs in a child
process, because pythonfmu imports the slave script to read its variables and that copy must not
stay in the process that later runs the FMUs.

After packaging, every FMU is checked with ``fmpy.validate_fmu`` and a build is refused if it
reports any problem.  ``ensure_fmus`` rebuilds only FMUs whose sources changed: the FMU carries the
SHA-256 of its sources in ``resources/ftq_build_hash.txt``.

Command line: ``python -m ftq_fmu.fmu.build [--dest DIR] [--force] [NAME ...]``.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
CORE = HERE.parent / "core"
HASH_FILE = "ftq_build_hash.txt"


@dataclass(frozen=True)
class FmuSpec:
    name: str  # model identifier and FMU file stem
    script: str  # slave script under slaves/
    package: str  # unique name of the bundled core package

    @property
    def filename(self) -> str:
        return f"{self.name}.fmu"


SPECS = {
    s.name: s
    for s in (
        FmuSpec("FtqPlant", "ftq_plant_slave.py", "ftqcore_plant"),
        FmuSpec("FtqDifferentiator", "ftq_differentiator_slave.py", "ftqcore_differentiator"),
        FmuSpec("FtqController", "ftq_controller_slave.py", "ftqcore_controller"),
        FmuSpec("FtqReference", "ftq_reference_slave.py", "ftqcore_reference"),
        FmuSpec("FtqPid", "ftq_pid_slave.py", "ftqcore_pid"),
    )
}


class FmuBuildError(RuntimeError):
    """An FMU could not be built or does not validate."""


def core_files() -> list[Path]:
    """The core modules bundled into every FMU (the monolithic loop is not needed inside)."""
    return sorted(p for p in CORE.glob("*.py") if p.name != "closed_loop.py")


def source_hash(spec: FmuSpec) -> str:
    import pythonfmu

    h = hashlib.sha256()
    h.update(f"pythonfmu {pythonfmu.__version__}\n{spec}\n".encode())
    for p in [HERE / "slaves" / spec.script, HERE / "slave_base.py", HERE / "build.py", *core_files()]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def built_hash(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as zf:
            return zf.read(f"resources/{HASH_FILE}").decode().strip()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None


def default_fmu_dir() -> Path:
    """``$FTQ_FMU_DIR``, else the repository's ``fmus/`` folder, else a per-user cache."""
    if os.environ.get("FTQ_FMU_DIR"):
        return Path(os.environ["FTQ_FMU_DIR"])
    repo = HERE.parents[2]
    if (repo / "pyproject.toml").exists() and (repo / "fmus").is_dir():
        return repo / "fmus"
    return Path.home() / ".cache" / "ftq-fmu" / "fmus"


def _build_here(spec: FmuSpec, dest: Path) -> Path:
    """Package one FMU (runs in the child process)."""
    from pythonfmu.builder import FmuBuilder

    with tempfile.TemporaryDirectory(prefix=f"ftq_{spec.name}_") as tmp:
        stage = Path(tmp)
        pkg = stage / spec.package
        pkg.mkdir()
        for f in core_files():
            shutil.copy2(f, pkg / f.name)
        shutil.copy2(HERE / "slave_base.py", pkg / "_slave_base.py")
        script = stage / spec.script
        shutil.copy2(HERE / "slaves" / spec.script, script)
        (stage / HASH_FILE).write_text(source_hash(spec) + "\n")
        out = FmuBuilder.build_FMU(
            script, dest=dest / spec.filename, project_files=[pkg, stage / HASH_FILE],
            needsExecutionTool="true", canHandleVariableCommunicationStepSize="true",
        )  # fmt: skip
    return Path(out)


def validate(fmu: Path) -> list[str]:
    from fmpy.validation import validate_fmu

    return validate_fmu(str(fmu))


def build(names=None, dest: Path | None = None, force: bool = False, quiet: bool = False) -> list[Path]:
    """Build (in a child process) the named FMUs, or all, that are missing or stale; validate them."""
    dest = Path(dest or default_fmu_dir())
    dest.mkdir(parents=True, exist_ok=True)
    names = list(names or SPECS)
    unknown = [n for n in names if n not in SPECS]
    if unknown:
        raise FmuBuildError(f"unknown FMU name(s) {unknown}; known: {sorted(SPECS)}")
    stale = [n for n in names if force or built_hash(dest / SPECS[n].filename) != source_hash(SPECS[n])]
    if stale:
        if not quiet:
            print(f"building FMUs {', '.join(stale)} into {dest}", file=sys.stderr)
        cmd = [sys.executable, "-m", "ftq_fmu.fmu.build", "--child", "--dest", str(dest), *stale]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise FmuBuildError(f"building {stale} failed:\n{proc.stdout}\n{proc.stderr}")
        for n in stale:
            problems = validate(dest / SPECS[n].filename)
            if problems:
                (dest / SPECS[n].filename).unlink(missing_ok=True)
                raise FmuBuildError(f"{SPECS[n].filename} does not validate: {problems}")
    return [dest / SPECS[n].filename for n in names]


ensure_fmus = build


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Build the ftq-fmu FMUs (pythonfmu) and validate them (fmpy).")
    ap.add_argument("names", nargs="*", help=f"FMUs to build (default all: {', '.join(SPECS)})")
    ap.add_argument("--dest", type=Path, default=None, help="output folder (default: %(default)s)")
    ap.add_argument("--force", action="store_true", help="rebuild even if up to date")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        for n in a.names:
            _build_here(SPECS[n], a.dest)
        return 0
    try:
        for path in build(a.names, a.dest, a.force):
            print(path)
    except FmuBuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
