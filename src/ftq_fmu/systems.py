"""The project's SSP systems: hand-written sources under ``ssp/`` and their ``.ssp`` archives.

Sources (edited by hand, XSD-validated, checked against the FMUs when an archive is built):
``ssp/systems/<name>.ssd``, one per topology, and the parameter sets ``ssp/parameters/*.ssv``
they bind.  A set states only what differs from the FMUs' start values (each block's table in
``ftq_fmu.core``, over which the FMU build lays the paper's sets, ``fmu.catalog.paper_sets``).
Variants of a topology are parameter sets chosen by name (``--parameter-set``; a component's
first set is its default): the default system's ``noise`` set is the noise experiment.

``build_system`` packages ``<name>.ssp`` with the FMUs it needs, rebuilding what is stale, and
checks every connector and parameter of the SSD and its sets against those FMUs, as a run would
(``check_sources``); ``ensure_system`` is what ``master/run.py`` calls before it
opens one of these archives.

Systems (``system_names()``):
- ``system``: reference, plant, differentiator, controller - the paper's observer-based loop (Fig. 3);
  parameter sets ``paper`` and ``noise`` (measurement noise 0.001, zero initial errors, certified
  gains at alpha = 8: Figs. 8-12);
- ``system_true``: the FL controller fed with the plant's true state (no differentiator);
- ``system_pid``: the hierarchical PID baseline of Sec. 5.1 as ``controller``;
- ``system_pid_est``: the PID on the differentiator's estimates of position, yaw and their rates
  (attitude and body rates measured), the like-with-like pairing of ``system``;
- ``system_output_hold``: ``system`` with the plant's measurements also wired to the controller, whose
  ``hold_mode = "pd"`` holds on them until T_max (Sec. 4.1's output-based controller);
- ``system_disturbance``: ``system`` plus the ``disturbance`` block (FtqDisturbance) on the plant's
  disturbance inputs, its set the slowly varying case (Corollary 4.1, ``claims.disturbance_claim``).
"""

from __future__ import annotations

import hashlib
import shutil
import tempfile
import zipfile
from pathlib import Path

from sspmaster.errors import SspError
from sspmaster.ssp.writer import write_archive

from .core.differentiator import VARIABLES as DIFFERENTIATOR
from .core.differentiator import DifferentiatorGains
from .fmu.build import build as build_fmus
from .fmu.build import built_hash, default_dest, default_fmu_dir
from .fmu.catalog import SPECS, FmuBuildError
from .paths import CHECKOUT, SSP_DIR, archive_dir, build_dir, build_lock

REPO = CHECKOUT  # None in an installed package (paths.py)
BUILD_HASH = "resources/ftq_build_hash.txt"
#: the differentiator's parameter set; the LMI tuner writes its gains into it:
#: ``ftq-tune --m all --mu 0.02 --alpha 40 --ssv ssp/parameters/differentiator.ssv`` (other entries kept)
TUNED_SSV = "differentiator.ssv"
#: the noise experiment's set: the certificates of TUNED_SSV scaled to alpha = 8, zero initial errors:
#: ``ftq-tune --m all --alpha 8 --scale-from ssp/parameters/differentiator.ssv --zero-initial-errors
#: --ssv ssp/parameters/differentiator_noise.ssv``
NOISE_SSV = "differentiator_noise.ssv"
#: the parameter set of the default system that is the noise experiment (Figs. 8-12)
NOISE_SET = "noise"


def noise_alpha() -> float:
    """The alpha of the noise experiment's set (its one home is that SSV)."""
    from sspmaster.ssp.reader import read_ssv

    path = SSP_DIR / "parameters" / NOISE_SSV
    return float(next(p.value for p in read_ssv(path, str(path)) if p.name == "alpha"))


def system_names() -> list[str]:
    """The systems this project defines: the stems of ``ssp/systems/*.ssd``."""
    return sorted(p.stem for p in (SSP_DIR / "systems").glob("*.ssd"))


def _ssd_resources(ssd: Path) -> tuple[list[str], list[str]]:
    """(FMU file names, SSV file names) an SSD source refers to under resources/."""
    from sspmaster.ssp.model import NS
    from sspmaster.ssp.xmlsafe import parse_file

    tree = parse_file(ssd)
    fmus = [c.get("source").removeprefix("resources/") for c in tree.iterfind(".//ssd:Component", NS)]
    ssvs = [
        b.get("source").removeprefix("resources/")
        for b in tree.iterfind(".//ssd:ParameterBinding", NS)
        if b.get("source")
    ]
    return list(dict.fromkeys(fmus)), list(dict.fromkeys(ssvs))


FMI3_SUFFIX = "-fmi3"  # <name>-fmi3.ssp: the archive of system <name> with the FMI 3.0 builds of its FMUs
PORTABLE_SUFFIX = "-portable"  # <name>[-fmi3]-portable.ssp: ... with the portable builds (older Linux)


def archive_suffix(fmi: int = 2, portable: bool = False) -> str:
    """What ``python -m ftq_fmu.systems`` adds to a system's name for a build other than the everyday FMI 2.0 one."""
    return (FMI3_SUFFIX if fmi == 3 else "") + (PORTABLE_SUFFIX if portable else "")


def archive_path(name: str) -> Path:
    """Where this project builds the archive of system ``name`` (paths.archive_dir)."""
    return archive_dir(name) / f"{name}.ssp"


def known_system(archive: Path) -> str | None:
    """The source name of an archive this project builds: ``<name>.ssp`` where it builds it, or a
    bare ``<name>.ssp`` that does not exist where it is given (found in its build folder)."""
    archive = Path(archive)
    name = archive.stem
    if archive.suffix != ".ssp" or not (SSP_DIR / "systems" / f"{name}.ssd").is_file():
        return None
    homes = {d.resolve() for d in (archive_dir(name), SSP_DIR, *([CHECKOUT] if CHECKOUT else []))}
    if archive.resolve().parent in homes:
        return name
    if _named_as_the_readme_does(archive):
        return name
    return None


def _named_as_the_readme_does(archive: Path) -> bool:
    """A bare ``<name>.ssp`` or ``ssp/<name>.ssp`` that does not exist here: the project's system."""
    return not archive.exists() and archive.parent in (Path("."), Path("ssp"))


def _archive_hash(ssd: Path, fmus: list[str], ssvs: list[str], fmu_dir: Path) -> str:
    h = hashlib.sha256(ssd.read_bytes())
    for s in ssvs:
        h.update((SSP_DIR / "parameters" / s).read_bytes())
    for f in fmus:
        h.update((built_hash(fmu_dir / f) or "missing").encode())
    return h.hexdigest()


def build_system(
    name: str,
    dest: Path | None = None,
    fmu_dir: Path | None = None,
    force: bool = False,
    fmi: int = 2,
    portable: bool = False,
) -> Path:
    """Package ``ssp/systems/<name>.ssd`` with its parameter sets and FMUs into an .ssp archive;
    ``fmi=3``: with the FMI 3.0 builds of the FMUs (the same SSD: their variables have the same names);
    ``portable``: with the portable builds (``build(portable=True)``, for older Linux)."""
    ssd = SSP_DIR / "systems" / f"{name}.ssd"
    if not ssd.is_file():
        raise SspError(f"no system source {ssd.name} in {ssd.parent}")
    if dest is None and (fmi == 3 or portable):
        raise SspError(
            f"the {archive_suffix(fmi, portable)[1:]} build of {name}.ssp needs a destination "
            "(the default is the everyday FMI 2.0 archive's)"
        )
    dest = Path(dest or archive_path(name))
    fmus, ssvs = _ssd_resources(ssd)
    by_file = {s.filename: s.name for s in SPECS.values()}
    made = build_fmus([by_file[f] for f in fmus if f in by_file], fmu_dir, fmi=fmi, portable=portable)
    # where the FMUs are: a portable build without zig is the everyday one, in the everyday folder
    fmu_dir = Path(fmu_dir) if fmu_dir else made[0].parent if made else default_dest(fmi, portable)
    digest = _archive_hash(ssd, fmus, ssvs, fmu_dir)
    if not force and _archive_is(dest, digest):  # a current archive is used where it is, writable or not
        return dest
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        with build_lock(dest.parent):  # concurrent first runs: one builds, the others find it current
            return _package(name, dest, ssd, fmus, ssvs, fmu_dir, digest, force)
    except OSError as exc:
        raise FmuBuildError(
            f"{name}.ssp must be built, and its folder {dest.parent} cannot be written ({exc.strerror or exc}); "
            "set FTQ_BUILD_DIR to a folder that can"
        ) from None


def _archive_is(dest: Path, digest: str) -> bool:
    try:
        with zipfile.ZipFile(dest) as zf:
            return zf.read(BUILD_HASH).decode().strip() == digest
    except (KeyError, OSError, zipfile.BadZipFile):
        return False


def _package(name, dest, ssd, fmus, ssvs, fmu_dir, digest, force) -> Path:
    """(Under the build lock) the archive ``dest`` of the system, unless another run just made it."""
    if not force and _archive_is(dest, digest):
        return dest
    resources = {f: fmu_dir / f for f in fmus}
    resources.update({s: SSP_DIR / "parameters" / s for s in ssvs})
    missing = [str(p) for p in resources.values() if not p.is_file()]
    if missing:
        raise SspError(f"cannot package {name}.ssp: missing {missing}")
    check_sources(ssd, resources)  # only what is (re)packaged: a current archive passed already
    return write_archive(dest, ssd, resources, {BUILD_HASH: digest.encode()})


def sources(name: str, fmu_dir: Path | None = None) -> tuple[Path, dict[str, Path]]:
    """(``ssp/systems/<name>.ssd``, {resource name: file}) of a project system, FMUs from ``fmu_dir``."""
    fmu_dir = Path(fmu_dir or default_fmu_dir())
    ssd = SSP_DIR / "systems" / f"{name}.ssd"
    fmus, ssvs = _ssd_resources(ssd)
    return ssd, {**{f: fmu_dir / f for f in fmus}, **{s: SSP_DIR / "parameters" / s for s in ssvs}}


def check_sources(ssd: Path, resources: dict[str, Path]) -> tuple[str, ...]:
    """Check an SSD source and the resources it names exactly as the master checks a run of it, for
    every parameter set (``sspmaster.run.check_system``): errors name the SSD and SSV files and lines."""
    from sspmaster.run import check_system

    with tempfile.TemporaryDirectory(prefix="ftq_check_") as tmp:
        root = Path(tmp)
        (root / "resources").mkdir()
        shutil.copy2(ssd, root / ssd.name)  # under its own name, so that errors name the source file
        for rel, path in resources.items():
            shutil.copy2(path, root / "resources" / rel)
        return check_system(root, ssd.name)


def tuned_differentiator(path: Path | None = None):
    """(DifferentiatorGains, method) of the tuner's parameter set, as the default system binds it."""
    from sspmaster.ssp.reader import read_ssv

    path = Path(path or SSP_DIR / "parameters" / TUNED_SSV)
    from .fmu.declaration import core_parameters

    p = core_parameters(DIFFERENTIATOR, {x.name: x.value for x in read_ssv(path, str(path))})
    return DifferentiatorGains.from_parameters(p), p["method"]


def ensure_system(archive: str | Path) -> Path:
    """Build ``archive`` if it is one of this project's systems (or FMUs) and is missing or stale.

    The lookup, as the README names things: a path that exists is used as it is; a bare
    ``system.ssp`` or ``ssp/<name>.ssp`` that does not exist in the working folder is the project's
    system of that name, and ``fmus/<Model>.fmu`` (``fmus/fmi3/<Model>.fmu``) the project's FMU, each
    built where the project builds it, from any folder and after a plain ``pip install``."""
    archive = Path(archive)
    if archive.suffix.lower() == ".fmu":
        return _project_fmu(archive)
    if archive.stem.endswith(FMI3_SUFFIX):  # <name>-fmi3.ssp: the system with the FMI 3.0 FMUs
        name = known_system(archive.with_name(archive.stem.removesuffix(FMI3_SUFFIX) + ".ssp"))
        home = archive_path(name).with_name(archive.name) if name else None
        if name is None or archive.exists() and archive.resolve() != home.resolve():
            return archive
        return build_system(name, dest=home, fmi=3)
    name = known_system(archive)
    if name is None:
        return archive
    where_built = build_dir() is not None or _named_as_the_readme_does(archive)
    return build_system(name, dest=None if where_built else archive)


def _project_fmu(path: Path) -> Path:
    """A project FMU where the project builds it, brought up to date; ``fmus/<Model>.fmu`` or
    ``fmus/fmi3/<Model>.fmu`` that does not exist here: the project's, built; any other FMU as it is."""
    if path.stem not in SPECS:
        return path
    home = default_fmu_dir().resolve()
    if path.exists():
        where = path.resolve().parent
        if where not in (home, home / "fmi3"):
            return path
        fmi = 3 if where == home / "fmi3" else 2
    elif path.parent in (Path("fmus"), Path("fmus/fmi3")):
        fmi = 3 if path.parent == Path("fmus/fmi3") else 2
    else:
        return path
    return build_fmus([path.stem], fmi=fmi)[0]


def main(argv=None) -> int:
    import argparse

    from .options import TOOL_EXIT_CODES

    ap = argparse.ArgumentParser(
        prog="python -m ftq_fmu.systems",
        epilog=TOOL_EXIT_CODES,
        description="Build the .ssp archives of the project's systems (ssp/systems/*.ssd).",
    )
    ap.add_argument("names", nargs="*", help=f"systems (default all: {', '.join(system_names())})")
    ap.add_argument("--force", action="store_true", help="build the archives even where they are current")
    ap.add_argument(
        "--fmi",
        type=int,
        choices=(2, 3),
        default=2,
        help="3: the archives with the FMI 3.0 builds of the FMUs, as <name>-fmi3.ssp beside the 2.0 ones",
    )
    ap.add_argument(
        "--portable",
        action="store_true",
        help="the archives with the portable FMUs (python -m ftq_fmu.fmu.build --portable: glibc >= 2.17), "
        "as <name>[-fmi3]-portable.ssp",
    )
    a = ap.parse_args(argv)
    for name in a.names or system_names():
        suffix = archive_suffix(a.fmi, a.portable)
        dest = archive_path(name).with_name(f"{name}{suffix}.ssp") if suffix else None
        print(build_system(name, dest=dest, force=a.force, fmi=a.fmi, portable=a.portable))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
