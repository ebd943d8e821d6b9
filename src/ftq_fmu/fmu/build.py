"""Build the ftq-fmu FMUs with pythonfmu.

Each FMU is built from its slave script in ``slaves/`` plus a private copy of the numerical core
(``ftq_fmu/core``, all of it) and the adapter (``slave_base.py``, ``_runtime.py``), bundled as the
package ``ftqcore_<fmu>``: the slave imports ``ftq_fmu.core...`` and ``ftq_fmu.fmu.slave_base`` by
their real names, and the build rewrites that one import root (``vendor``).  The code needs only
Python's standard library, and two FMUs never share a module name.  The build runs in a child
process, because pythonfmu imports the slave script to read its variables and that copy must not
stay in the process that later runs the FMUs.

After packaging, the build finishes each FMU (``finish``):

- **Start values**: the block's table defaults (``ftq_fmu.core.variables``) with the paper's
  parameter set of the component over them (``paper_sets``, the sets ``ssp/systems/system.ssd``
  binds first: the certified differentiator gains among them) become the FMU's start values, in
  ``modelDescription.xml`` and in ``resources/ftq_start_values.json`` (which the slave reads), so
  an FMU used with no SSP around it runs the paper's configuration.
  ``set_start_values`` does the same for ``ftq-tune --fmu``.  The GUID is a hash of the model
  description, so it changes whenever the description does.
- **Native loader** (Linux): pythonfmu's binary runs only in a process that already has Python.
  ``native/ftq_loader.c``, compiled here with the system C compiler, becomes
  ``binaries/linux64/<model>.so``; where the host has no Python it starts the interpreter the FMU
  carries, and it forwards every FMI call to pythonfmu's binary (``<model>.pythonfmu.so``).
  Without a C compiler the FMU keeps pythonfmu's binary alone (Python hosts only) and the build
  says so.
- **Carried interpreter** (``carried_files``, ``interpreter.py``): the building CPython's library
  and the standard-library modules the slave imports, under ``resources/python``; the FMU then
  says ``needsExecutionTool="false"``.  ``--light`` (or a Python without a shared library) leaves
  it out: the loader then starts the Python recorded at build time (``resources/ftq_runtime.json``).
- **Documentation**: ``documentation/index.html`` (``documentation.py``).

Every FMU is then checked with ``fmpy.validate_fmu`` and a build is refused if it reports any
problem.  ``ensure_fmus`` rebuilds only FMUs whose sources changed: the FMU carries the SHA-256 of
its sources (and of its start values and the building Python) in ``resources/ftq_build_hash.txt``.

Command line: ``python -m ftq_fmu.fmu.build [--dest DIR] [--force] [NAME ...]``.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path

from ..errors import FtqError
from ..paths import SSP_DIR, build_lock, fmu_dir
from ._runtime import START_VALUES_FILE  # read by slave_base.py inside the FMU

HERE = Path(__file__).resolve().parent
CORE = HERE.parent / "core"
NATIVE = HERE / "native"
PARAMETERS = SSP_DIR / "parameters"
HASH_FILE = "ftq_build_hash.txt"
RUNTIME_FILE = "ftq_runtime.json"  # read by _runtime.py inside the FMU
EXITFIX = "libftq_exitfix.so"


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

PAPER_SYSTEM = "system.ssd"  # the paper's system: its components' first sets are the FMUs' start values


@functools.lru_cache(maxsize=1)
def paper_sets() -> dict[str, str | None]:
    """{FMU name: the parameter set (under ssp/parameters/) that, over the block's table defaults, gives
    it its start values}: the first set its component binds in the paper's system
    (``ssp/systems/system.ssd``), else in the first other system that uses it; None: the defaults.
    Read from the SSDs, which are the one home of what binds what."""
    from ..ssp.model import NS
    from ..ssp.xmlsafe import parse_file

    systems = SSP_DIR / "systems"
    ssds = [systems / PAPER_SYSTEM, *sorted(p for p in systems.glob("*.ssd") if p.name != PAPER_SYSTEM)]
    out: dict[str, str | None] = {}
    for ssd in ssds:
        for comp in parse_file(ssd).iterfind(".//ssd:Component", NS):
            name = Path(comp.get("source", "")).stem
            if name in SPECS and name not in out:
                binding = comp.find("ssd:ParameterBindings/ssd:ParameterBinding", NS)
                out[name] = Path(binding.get("source")).name if binding is not None else None
    return {name: out.get(name) for name in SPECS}


class FmuBuildError(FtqError):
    """An FMU could not be built or does not validate."""


#: the adapter modules an FMU carries (under fmu/ of its vendored package), besides its script and
#: all of ``ftq_fmu/core`` (under core/)
VENDORED_ADAPTER = ("slave_base.py", "_runtime.py")
IMPORT_ROOT = "ftq_fmu"
_IMPORT = re.compile(rf"^(\s*)(from|import) {IMPORT_ROOT}(?=[.\s])", re.M)


def core_files() -> list[Path]:
    """The core modules: every FMU carries all of them (and nothing else of the package but the adapter)."""
    return sorted(CORE.glob("*.py"))


def vendored_files() -> dict[str, Path]:
    """{path inside the vendored package: source} for everything an FMU carries but its script."""
    out = {f"core/{p.name}": p for p in core_files()}
    out.update({f"fmu/{name}": HERE / name for name in VENDORED_ADAPTER})
    return out


def vendor(text: str, package: str, label: str) -> str:
    """``text`` with its ``ftq_fmu`` imports moved to the import root ``package``."""
    out = _IMPORT.sub(rf"\1\2 {package}", text)
    if re.search(rf"^\s*(from|import) {IMPORT_ROOT}\b", out, re.M):
        raise FmuBuildError(f"{label}: an import of {IMPORT_ROOT} is left after vendoring")
    return out


def _sources(spec: FmuSpec) -> list[Path]:
    fixed = [HERE / "slaves" / spec.script, HERE / "build.py", HERE / "documentation.py", HERE / "interpreter.py"]
    return [*fixed, *vendored_files().values(), *sorted(NATIVE.glob("*.c"))]


def source_hash(spec: FmuSpec, light: bool = False) -> str:
    """What a built FMU depends on: its sources, its start values, pythonfmu, the building Python and
    whether it carries that Python (``light``: it does not)."""
    import pythonfmu

    h = hashlib.sha256()
    runtime = json.dumps(python_runtime(), sort_keys=True)
    h.update(f"pythonfmu {pythonfmu.__version__}\n{spec}\n{runtime}\nlight={light}\n".encode())
    for p in [*_sources(spec), *filter(None, [paper_set(spec.name)])]:
        h.update(p.name.encode())
        h.update(p.read_bytes() if p.is_file() else b"missing")
    return h.hexdigest()


def paper_set(name: str) -> Path | None:
    first = paper_sets()[name]
    return PARAMETERS / first if first else None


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
    host = "In a Python host it runs in that host's interpreter (CPython 3.10 or newer, no package needed)."
    if carried:
        how = (
            f"Self-contained: in a host with no Python the linux64 binary starts the CPython {major_minor} "
            "interpreter the FMU carries (resources/python: its shared library and the standard-library modules "
            f"the FMU uses). {host}"
        )
    elif native:
        how = (
            f"The linux64 binary loads libpython itself when its host has no Python: {rt['soname']} of CPython "
            f"{major_minor}, where that Python was installed when the FMU was built (recorded in "
            f"resources/ftq_runtime.json; override: FTQ_FMU_LIBPYTHON). {host}"
        )
    else:
        how = f"It loads only in a process that already runs Python (built without a C compiler). {host}"
    floor = platform_floor(binaries or {})
    return f"Runtime: Linux x86_64{floor} (or win64 in a Python host). {how}"


_SYMBOL_VERSION = re.compile(rb"(GLIBC|GLIBCXX|CXXABI)_([0-9]+(?:\.[0-9]+)+)")


def platform_floor(binaries: dict[str, bytes]) -> str:
    """The newest glibc, libstdc++ (GLIBCXX) and C++ ABI symbol versions the Linux binaries ask for
    (the loader, pythonfmu's binary, the carried libpython and extension modules), as
    ``" with glibc >= 2.35, GLIBCXX_3.4.30"``: the oldest system that can load the FMU."""
    newest: dict[str, tuple[int, ...]] = {}
    for name, data in binaries.items():
        linux = name.startswith(("binaries/linux64/", "resources/python/"))  # the carried interpreter too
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


def built_hash(fmu: Path) -> str | None:
    try:
        with zipfile.ZipFile(fmu) as zf:
            return zf.read(f"resources/{HASH_FILE}").decode().strip()
    except (OSError, KeyError, zipfile.BadZipFile):
        return None


def default_fmu_dir() -> Path:
    """``$FTQ_FMU_DIR``, else the checkout's ``fmus/``, else the per-user cache (paths.fmu_dir)."""
    return fmu_dir()


def _build_here(spec: FmuSpec, dest: Path, light: bool = False) -> Path:
    """Package one FMU with pythonfmu (runs in the child process)."""
    from pythonfmu.builder import FmuBuilder

    with tempfile.TemporaryDirectory(prefix=f"ftq_{spec.name}_") as tmp:
        stage = Path(tmp)
        pkg = stage / spec.package
        for sub in ("core", "fmu"):
            (pkg / sub).mkdir(parents=True)
            (pkg / sub / "__init__.py").write_text("")
        # importing anything of the package first checks the Python (_runtime.py)
        (pkg / "__init__.py").write_text("from .fmu import _runtime  # noqa: F401\n")
        for rel, src in vendored_files().items():
            (pkg / rel).write_text(vendor(src.read_text(), spec.package, str(src)))
        script = stage / spec.script
        source = HERE / "slaves" / spec.script
        script.write_text(vendor(source.read_text(), spec.package, str(source)))
        (stage / HASH_FILE).write_text(source_hash(spec, light) + "\n")
        (stage / RUNTIME_FILE).write_text(json.dumps(python_runtime(), indent=1) + "\n")
        out = FmuBuilder.build_FMU(
            script,
            dest=dest / spec.filename,
            project_files=[pkg, stage / HASH_FILE, stage / RUNTIME_FILE],
            needsExecutionTool="true",
            canHandleVariableCommunicationStepSize="true",
            canGetAndSetFMUstate="true",  # the whole slave (slave_base: _get_fmu_state), not only its variables
            canSerializeFMUstate="true",
        )
    return Path(out)


def c_compiler() -> str | None:
    """``$CC``, else ``cc`` or ``gcc`` on the PATH (Linux only: the loader uses dlopen)."""
    if not sys.platform.startswith("linux"):
        return None
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def compile_native(name: str, out_dir: Path, carried: bool = False) -> dict[str, bytes]:
    """The FMU's linux64 loader and exit fix, compiled for this Python: {file name: bytes}.

    ``carried``: the loader starts the interpreter the FMU carries (``interpreter.py``), compiled
    against this Python's headers for its ``PyConfig``."""
    import fmpy

    from . import interpreter

    cc = c_compiler()
    rt = python_runtime()
    includes = [f"-I{Path(fmpy.__file__).parent / 'c-code'}"]
    defines = {
        "FTQ_MODEL": name,
        "FTQ_LIBPYTHON": rt["libpython"],
        "FTQ_LIBPYTHON_SONAME": rt["soname"],
        "FTQ_PYTHONHOME": rt["home"],
    }
    if carried:
        includes.append(f"-I{interpreter.headers()}")
        defines.update(FTQ_CARRIED_LIB=interpreter.libpython().name, FTQ_CARRIED_VERSION=interpreter.VERSION)
    flags = ["-shared", "-fPIC", "-O2", "-Wall", "-Wno-format-truncation"]
    jobs = {
        f"{name}.so": [
            *flags,
            *includes,
            *(f"-D{k}={json.dumps(v)}" for k, v in defines.items()),
            str(NATIVE / "ftq_loader.c"),
            "-ldl",
            "-lpthread",
        ],
        EXITFIX: [*flags, str(NATIVE / "ftq_exitfix.c")],
    }
    out = {}
    for fname, args in jobs.items():
        target = out_dir / fname
        proc = subprocess.run([cc, *args, "-o", str(target)], capture_output=True, text=True)
        if proc.returncode != 0:
            raise FmuBuildError(f"compiling {fname} with {cc} failed:\n{proc.stderr}")
        out[fname] = target.read_bytes()
    return out


def _format(value, type_: str) -> str:
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Real":
        return repr(float(value))
    return str(int(value)) if type_ == "Integer" else str(value)


def _parse(text: str, type_: str):
    if type_ == "Boolean":
        return text in ("true", "1")
    if type_ == "Real":
        return float(text)
    return int(text) if type_ in ("Integer", "Enumeration") else text


def _set_starts(root, values: dict, label: str) -> dict:
    """Write ``values`` as start attributes; return every start value of the description, typed."""
    variables = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    unknown = sorted(set(values) - set(variables))
    if unknown:
        raise FmuBuildError(f"{label}: no variable(s) {unknown} in the FMU; known: {sorted(variables)}")
    starts = {}
    for name, sv in variables.items():
        typed = next(iter(sv))
        type_ = typed.tag
        if name in values:
            if sv.get("causality") not in ("parameter", "input"):
                raise FmuBuildError(f"{label}: {name} is a {sv.get('causality')}, not a parameter or input")
            typed.set("start", _format(values[name], type_))
        if typed.get("start") is not None:
            starts[name] = _parse(typed.get("start"), type_)
    return starts


def _guid(root) -> str:
    """A GUID that is a hash of the model description without it: it changes with the description."""
    from lxml import etree

    root.set("guid", "")
    stamp = root.attrib.pop("generationDateAndTime", None)  # not content: a rebuild keeps its GUID
    digest = hashlib.sha256(etree.tostring(root, method="c14n")).hexdigest()
    if stamp is not None:
        root.set("generationDateAndTime", stamp)
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, "ftq-fmu:" + digest)) + "}"


def finished_bytes(
    fmu: Path,
    values: dict | None = None,
    native: dict[str, bytes] | None = None,
    label: str = "",
    carried: dict[str, bytes] | None = None,
) -> bytes:
    """The FMU ``fmu`` with start values, description, GUID, documentation, native loader and (``carried``:
    {path: bytes} under resources/) the interpreter it carries, as bytes."""
    import io

    from fmpy import read_model_description
    from lxml import etree

    from . import interpreter
    from .documentation import index_html

    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist()}
    root = etree.fromstring(entries["modelDescription.xml"])
    name = root.find("CoSimulation").get("modelIdentifier")
    binary = f"binaries/linux64/{name}.so"
    if native is not None:
        entries[f"binaries/linux64/{name}.pythonfmu.so"] = entries.pop(binary)
        entries.update({f"binaries/linux64/{f}": data for f, data in native.items()})
    entries.update(carried or {})
    has_loader = f"binaries/linux64/{name}.pythonfmu.so" in entries
    self_contained = has_loader and any(f.startswith(f"{interpreter.HOME}/lib/libpython") for f in entries)
    # a self-contained FMU needs no tool of its exporter; a light one needs an installed Python
    root.find("CoSimulation").set("needsExecutionTool", "false" if self_contained else "true")
    starts = _set_starts(root, values or {}, label or str(fmu))
    runtime = runtime_requirements(has_loader, entries, self_contained)
    base = (root.get("description") or "").split(" Runtime: ")[0].removesuffix(".")
    root.set("description", f"{base}. {runtime}")
    root.set("guid", _guid(root))
    entries["modelDescription.xml"] = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    entries[f"resources/{START_VALUES_FILE}"] = (json.dumps(starts, indent=1) + "\n").encode()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for fname, data in entries.items():
            if not fname.startswith("documentation/"):
                zf.writestr(fname, data)
    buf.seek(0)
    md = read_model_description(buf)
    with zipfile.ZipFile(buf, "a", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("documentation/index.html", index_html(md, runtime))
    return buf.getvalue()


def finish(
    fmu: Path,
    values: dict | None = None,
    native: dict[str, bytes] | None = None,
    label: str = "",
    carried: dict[str, bytes] | None = None,
) -> Path:
    """Rewrite ``fmu`` in place (atomically): start values, description, GUID, documentation, native
    loader, carried interpreter."""
    from ..outputs import OutputFile

    data = finished_bytes(fmu, values, native, label, carried)
    with OutputFile(fmu, "FMU") as out:
        out.write_bytes(data)
    return Path(fmu)


def read_start_values(fmu: Path) -> dict:
    """The start values an FMU declares (from its ``modelDescription.xml``), typed."""
    from lxml import etree

    with zipfile.ZipFile(fmu) as zf:
        root = etree.fromstring(zf.read("modelDescription.xml"))
    return _set_starts(root, {}, str(fmu))


def paper_values(name: str) -> dict:
    """The values of the FMU's paper parameter set (``paper_sets``)."""
    from ..ssp.reader import read_ssv

    path = paper_set(name)
    if path is None:
        return {}
    if not path.is_file():
        raise FmuBuildError(f"{SPECS[name].filename}: its parameter set {path} is missing")
    return {p.name: p.value for p in read_ssv(path, str(path))}


def set_start_values(fmu: Path, values: dict) -> list[str]:
    """Make ``values`` the FMU's start values (new GUID); return fmpy's validation problems (none: ok)."""
    finish(fmu, values, label=f"start values for {Path(fmu).name}")
    return validate(fmu)


def validate(fmu: Path) -> list[str]:
    from fmpy.validation import validate_fmu

    return validate_fmu(str(fmu))


def carries_interpreter(light: bool = False) -> bool:
    """Whether a build here makes self-contained FMUs: not ``light``, a C compiler for the loader, and a
    building Python with a shared library to carry."""
    from . import interpreter

    return not light and c_compiler() is not None and interpreter.libpython() is not None


def build(
    names=None, dest: Path | None = None, force: bool = False, quiet: bool = False, light: bool | None = None
) -> list[Path]:
    """Build (in a child process) the named FMUs, or all, that are missing or stale; finish and validate them.

    ``light``: True builds FMUs that use an installed Python, False self-contained ones (they carry
    their interpreter, where this machine can make them), None (the default, as every run asks)
    keeps current FMUs of either kind and builds missing or stale ones self-contained."""
    can_carry = carries_interpreter()
    kinds = ({True, False} if can_carry else {True}) if light is None else {bool(light) or not can_carry}
    light = bool(light) or not can_carry
    dest = Path(dest or default_fmu_dir())
    dest.mkdir(parents=True, exist_ok=True)
    names = list(names or SPECS)
    unknown = [n for n in names if n not in SPECS]
    if unknown:
        raise FmuBuildError(f"unknown FMU name(s) {unknown}; known: {sorted(SPECS)}")
    with build_lock(dest):  # concurrent first runs: one builds, the others then find the FMUs current
        current = {n: {source_hash(SPECS[n], k) for k in kinds} for n in names}
        stale = [n for n in names if force or built_hash(dest / SPECS[n].filename) not in current[n]]
        if stale:
            _build_into(dest, stale, quiet, light)
    return [dest / SPECS[n].filename for n in names]


def _build_into(dest: Path, stale: list[str], quiet: bool, light: bool) -> None:
    """Build, finish and validate in a private folder, then move each FMU into ``dest`` atomically."""
    if not quiet:
        kind = "light" if light else "self-contained"
        print(f"building {kind} FMUs {', '.join(stale)} into {dest}", file=sys.stderr)
    if c_compiler() is None:
        print(
            "warning: no C compiler (cc): the FMUs get no native loader and load only in Python hosts", file=sys.stderr
        )
    if c_compiler() is not None:
        from .native import exitfix_library

        exitfix_library()  # for the master's hosts of other pythonfmu FMUs (cosim/quirks.py)
    with tempfile.TemporaryDirectory(prefix=".ftq_build_", dir=dest) as tmp:
        tmp = Path(tmp)
        cmd = [sys.executable, "-m", "ftq_fmu.fmu.build", "--child", "--dest", str(tmp), *stale]
        cmd += ["--light"] if light else []
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise FmuBuildError(f"building {stale} failed:\n{proc.stdout}\n{proc.stderr}")
        for n in stale:
            path = tmp / SPECS[n].filename
            native = compile_native(n, tmp, carried=not light) if c_compiler() else None
            carried = None if light else carried_files(path, SPECS[n])
            label = f"{paper_sets()[n] or 'defaults'} -> {SPECS[n].filename}"
            finish(path, paper_values(n), native, label, carried)
            problems = validate(path)
            if problems:
                raise FmuBuildError(f"{SPECS[n].filename} does not validate: {problems}")
            os.replace(path, dest / SPECS[n].filename)


def carried_files(fmu: Path, spec: FmuSpec) -> dict[str, bytes]:
    """What a self-contained FMU adds to pythonfmu's package, {path inside the FMU: bytes}: the interpreter
    (``interpreter.bundle``), its resources precompiled, and pythonfmu's ``__init__`` without the builder
    (an FMU builds nothing; the builder alone imports zipfile, argparse, hashlib and ctypes)."""
    from . import interpreter

    with tempfile.TemporaryDirectory(prefix="ftq_carried_") as tmp:
        tmp = Path(tmp)
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(tmp, [n for n in zf.namelist() if n.startswith("resources/")])
        resources = tmp / "resources"
        init = resources / "pythonfmu" / "__init__.py"
        text = init.read_text()
        init.write_text(re.sub(r"^from \.builder import FmuBuilder\n", "", text, flags=re.M))
        try:
            out = interpreter.bundle(resources, Path(spec.script).stem)
        except interpreter.BundleError as exc:
            raise FmuBuildError(f"{spec.filename}: {exc}") from None
        for path in [init, *resources.rglob("__pycache__/*.pyc")]:
            out[path.relative_to(tmp).as_posix()] = path.read_bytes()
    return out


ensure_fmus = build


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Build the ftq-fmu FMUs (pythonfmu) and validate them (fmpy).")
    ap.add_argument("names", nargs="*", help=f"FMUs to build (default all: {', '.join(SPECS)})")
    ap.add_argument("--dest", type=Path, default=None, help="output folder (default: %(default)s)")
    ap.add_argument("--force", action="store_true", help="rebuild even if up to date")
    ap.add_argument(
        "--light",
        action="store_true",
        help="FMUs that use an installed Python where the host has none, instead of carrying their own (~0.3 MB, "
        "not ~2.5 MB)",
    )
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        for n in a.names:
            _build_here(SPECS[n], a.dest, a.light)
        return 0
    try:
        for path in build(a.names, a.dest, a.force, light=a.light):
            print(path)
    except FmuBuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
