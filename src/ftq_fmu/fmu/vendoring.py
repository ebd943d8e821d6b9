"""Packaging a block as a pythonfmu FMU: its slave script with a private copy of the code it runs.

An FMU carries its slave script (``slaves/``), all of ``ftq_fmu/core`` and the adapter
(``slave_base.py``, ``block.py``, ``declaration.py``, ``_runtime.py``), bundled as the package
``ftqcore_<block>_<tag>`` (``packaged_names``: the tag is the build's): the slave imports
``ftq_fmu.core...`` and ``ftq_fmu.fmu.slave_base`` by their real names, and ``vendor`` rewrites that
one import root, so two FMUs, or two builds of one, never share a module name.
The code needs only Python's standard library.  ``package`` runs in a child process of the build
(pythonfmu imports the slave script to read its variables, and that copy must not stay in the
process that later runs the FMUs).  ``carried_files`` is what a self-contained FMU adds: the
interpreter (``interpreter.py``) and its resources precompiled.
"""

from __future__ import annotations

import json
import re
import tempfile
import zipfile
from pathlib import Path

from .catalog import FmuBuildError, FmuSpec

HERE = Path(__file__).resolve().parent
CORE = HERE.parent / "core"
HASH_FILE = "ftq_build_hash.txt"
RUNTIME_FILE = "ftq_runtime.json"  # read by _runtime.py inside the FMU

#: the adapter modules an FMU carries (under fmu/ of its vendored package), besides its script and
#: all of ``ftq_fmu/core`` (under core/)
VENDORED_ADAPTER = ("slave_base.py", "block.py", "declaration.py", "_runtime.py")

IMPORT_ROOT = "ftq_fmu"

_IMPORT = re.compile(rf"^(\s*)(from|import) {IMPORT_ROOT}(?=[.\s])", re.M)


def core_files() -> list[Path]:
    """The core modules: every FMU carries all of them (and nothing else of the package but the adapter)."""
    return sorted(CORE.glob("*.py"))


def vendored_files(fmi: int = 2) -> dict[str, Path]:
    """{path inside the vendored package: source} for everything an FMU carries but its script; an
    FMI 3.0 FMU carries the FMI 3.0 adapter as its ``fmu/slave_base.py``."""
    out = {f"core/{p.name}": p for p in core_files()}
    out.update({f"fmu/{name}": HERE / name for name in VENDORED_ADAPTER})
    if fmi == 3:
        out["fmu/slave_base.py"] = HERE / "slave_base3.py"
    return out


#: hex digits of the build's source hash in its module names
TAG_LENGTH = 10
#: the exporter's Python package of each FMI version, as its builder bundles it
EXPORTER = {2: "pythonfmu", 3: "pythonfmu3"}


def packaged_names(spec: FmuSpec, fmi: int, stamp: str) -> tuple[str, str]:
    """(script file, core package) inside the FMU, named for the build (``stamp``, its source hash):
    ``ftq_plant_slave_<tag>.py`` and ``ftqcore_plant_<tag>`` (FMI 3.0: ``ftq3_...``, ``ftqcore3_...``).
    A host's Python imports a module once per name, so FMUs of two builds of one block (FMI 2.0 and
    3.0, everyday and portable, two versions) in one process must not share one: the second would run
    the first's code, with the first's GUID in its states."""
    script, pkg = spec.script, spec.package
    if fmi == 3:
        script, pkg = script.replace("ftq_", "ftq3_", 1), pkg.replace("ftqcore_", "ftqcore3_", 1)
    tag = build_tag(stamp)
    return f"{script.removesuffix('.py')}_{tag}.py", f"{pkg}_{tag}"


def build_tag(stamp: str) -> str:
    """The part of a build's stamp its module names carry (a valid identifier's part, whatever the stamp)."""
    return re.sub(r"\W", "_", stamp[:TAG_LENGTH])


def exporter_package(fmi: int, stamp: str) -> str:
    """The exporter's Python package inside the FMU, named for the build as the slave's modules are:
    ``pythonfmu_<tag>`` (FMI 3.0: ``pythonfmu3_<tag>``).  Left as ``pythonfmu``, the first FMU a
    Python host loads would give its pythonfmu to every pythonfmu FMU the host loads after it, of any
    exporter and version (0.6.6's ``Fmi2Slave`` under a 0.7.0 binary fails ``fmi2SetupExperiment``)."""
    return f"{EXPORTER[fmi]}_{build_tag(stamp)}"


def _private_exporter(fmu: Path, fmi: int, stamp: str) -> None:
    """Move the exporter's package inside ``fmu`` to ``exporter_package`` and every absolute import
    of it under resources/ with it (its own modules import each other relatively)."""
    exporter = EXPORTER[fmi]
    private, old = exporter_package(fmi, stamp), f"resources/{exporter}/"
    imports = re.compile(rf"^(\s*)(from|import) {exporter}(?=[.\s])", re.M)
    with zipfile.ZipFile(fmu) as zf:
        entries = [(i, zf.read(i)) for i in zf.infolist()]
    if not any(i.filename.startswith(old) for i, _ in entries):
        raise FmuBuildError(f"{fmu.name}: the builder bundled no {old}")
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        for info, data in entries:
            name = info.filename
            if name.startswith(old):
                name = f"resources/{private}/{name[len(old) :]}"
            if name.startswith("resources/") and name.endswith(".py"):
                data = imports.sub(rf"\1\2 {private}", data.decode()).encode()
            moved = zipfile.ZipInfo(name, info.date_time)
            moved.external_attr = info.external_attr
            zf.writestr(moved, data, zipfile.ZIP_DEFLATED)


def vendor(text: str, package: str, label: str) -> str:
    """``text`` with its ``ftq_fmu`` imports moved to the import root ``package``."""
    out = _IMPORT.sub(rf"\1\2 {package}", text)
    if re.search(rf"^\s*(from|import) {IMPORT_ROOT}\b", out, re.M):
        raise FmuBuildError(f"{label}: an import of {IMPORT_ROOT} is left after vendoring")
    return out


def _for_pythonfmu3(text: str) -> str:
    """pythonfmu3's builder finds the slave class by a base named ``Fmi3Slave`` in the script's text:
    name it beside ``BlockSlave`` (which derives from it, so the class is the same)."""
    out, n = re.subn(r"^class (\w+)\((\w+)\):", r"class \1(\2, Fmi3Slave):", text, count=1, flags=re.M)
    if n != 1:
        raise FmuBuildError("the slave script has no class to build")
    return out.replace("\nclass ", "\nfrom pythonfmu3 import Fmi3Slave  # noqa: E402\n\n\nclass ", 1)


def package(spec: FmuSpec, dest: Path, stamp: str, runtime: dict, fmi: int = 2) -> Path:
    """Package one FMU with pythonfmu, or pythonfmu3 for ``fmi=3`` (runs in the build's child
    process); ``stamp``: its source hash, ``runtime``: the building Python (``toolchain.python_runtime``)."""
    if fmi == 3:
        from pythonfmu3.builder import FmuBuilder

        options = {"canGetAndSetFMUState": "true", "canSerializeFMUState": "true"}
    else:
        from pythonfmu.builder import FmuBuilder

        options = {"canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true"}
    script_name, package_name = packaged_names(spec, fmi, stamp)
    with tempfile.TemporaryDirectory(prefix=f"ftq_{spec.name}_") as tmp:
        stage = Path(tmp)
        pkg = stage / package_name
        for sub in ("core", "fmu"):
            (pkg / sub).mkdir(parents=True)
            (pkg / sub / "__init__.py").write_text("")
        # importing anything of the package first checks the Python (_runtime.py)
        (pkg / "__init__.py").write_text("from .fmu import _runtime  # noqa: F401\n")
        for rel, src in vendored_files(fmi).items():
            (pkg / rel).write_text(vendor(src.read_text(), package_name, str(src)))
        script = stage / script_name
        source = spec.folder / spec.script
        text = vendor(source.read_text(), package_name, str(source))
        script.write_text(_for_pythonfmu3(text) if fmi == 3 else text)
        (stage / HASH_FILE).write_text(stamp + "\n")
        (stage / RUNTIME_FILE).write_text(json.dumps(runtime, indent=1) + "\n")
        out = FmuBuilder.build_FMU(
            script,
            # the folder: every builder names the FMU <model identifier>.fmu there (pythonfmu takes a
            # file name only from 0.6.7 on; the portable build's 0.6.6 does not)
            dest=dest,
            project_files=[pkg, stage / HASH_FILE, stage / RUNTIME_FILE],
            needsExecutionTool="true",
            canHandleVariableCommunicationStepSize="true",
            **options,  # FMU state: the whole slave (block.Block._get_fmu_state), not only its variables
        )
    out = Path(out)
    if out.name != spec.filename:
        raise FmuBuildError(f"{spec.script}: the builder wrote {out.name}, not {spec.filename}")
    _private_exporter(out, fmi, stamp)
    return out


_LAZY_CTYPES = """class _LazyCtypes:  # ftq-fmu: ctypes on first use (UInt64 values), not at import
    def __getattr__(self, name):
        import ctypes

        return getattr(ctypes, name)


ctypes = _LazyCtypes()"""


def carried_files(fmu: Path, spec: FmuSpec, fmi: int = 2, python=None) -> dict[str, bytes]:
    """What a self-contained FMU adds to pythonfmu's package, {path inside the FMU: bytes}: the interpreter
    (``interpreter.bundle`` of ``python``, an ``interpreter.CarriedPython``; default: the building one), its
    resources precompiled, and pythonfmu's ``__init__`` without the builder
    (an FMU builds nothing; the builder alone imports zipfile, argparse, hashlib and ctypes)."""
    from . import interpreter

    with tempfile.TemporaryDirectory(prefix="ftq_carried_") as tmp:
        tmp = Path(tmp)
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(tmp, [n for n in zf.namelist() if n.startswith("resources/")])
        resources = tmp / "resources"
        exporter = exporter_package(fmi, (resources / HASH_FILE).read_text().strip())
        init = resources / exporter / "__init__.py"
        text = init.read_text()
        init.write_text(re.sub(r"^from \.builder import FmuBuilder\n", "", text, flags=re.M))
        patched = [init]
        if fmi == 3:  # pythonfmu3 needs ctypes (which needs libffi) only for UInt64 values: import it then
            slave = resources / exporter / "fmi3slave.py"
            text = re.sub(r"^import ctypes$", _LAZY_CTYPES, slave.read_text(), count=1, flags=re.M)
            # its annotations name ctypes.c_uint64: not evaluated at import (PEP 563)
            future = "from __future__ import annotations\n\nimport json"
            slave.write_text(re.sub(r"^import json$", future, text, count=1, flags=re.M))
            patched.append(slave)
        try:
            module = (resources / "slavemodule.txt").read_text().strip()  # the builder's: the script's
            out = interpreter.bundle(resources, module, fmi, python)
        except interpreter.BundleError as exc:
            raise FmuBuildError(f"{spec.filename}: {exc}") from None
        for path in [*patched, *resources.rglob("__pycache__/*.pyc")]:
            out[path.relative_to(tmp).as_posix()] = path.read_bytes()
    return out
