"""Finishing a packaged FMU: start values, GUID, description, documentation, native binaries.

- **Start values**: the block's table defaults with the paper's parameter set of the component over
  them (``catalog.paper_values``) become the FMU's start values, in ``modelDescription.xml`` and in
  ``resources/ftq_start_values.json`` (which the slave reads), so an FMU used with no SSP around it
  runs the paper's configuration.  ``set_start_values`` does the same for ``ftq-tune --fmu``.
- **GUID**: a hash of the model description without it, so it changes whenever the description does.
- **Native loader** (Linux): pythonfmu's binary becomes ``<model>.pythonfmu.so`` behind the loader
  (``toolchain.compile_native``), which runs the FMU where its host has no Python.
- **Carried interpreter** (``vendoring.carried_files``): under ``resources/python``; the FMU then says
  ``needsExecutionTool="false"``.
- **Interface** (``resources/ftq_interface.txt``, ``interface_text``): the GUID and each variable's value
  reference, type, causality, variability and size, which the native loader checks every call against.
- **Documentation**: ``documentation/index.html`` (``documentation.py``) and the licence texts of what
  the FMU redistributes under ``documentation/licenses/`` (``licences.py``).
- **DefaultExperiment**: 0-40 s at 1 ms (``DEFAULT_EXPERIMENT``).
- **Linux binaries only**, no ``sources/`` (``_without_sources``); zip entries 0644/0755 with a fixed
  date (``zip_entry``).
- **The FMI 2.0 slave script** as a guard pythonfmu's binary can run again at every instantiation
  without making anything (``SLAVE_GUARD``, ``_instantiated_once``).
"""

from __future__ import annotations

import hashlib
import json
import uuid
import zipfile
from pathlib import Path

from ._runtime import INTERFACE_FILE, START_VALUES_FILE  # read inside the FMU
from .catalog import FmuBuildError
from .toolchain import runtime_requirements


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


#: FMI 3.0's types as the start-value code of FMI 2.0 reads them
_FMI3_AS_FMI2 = {"Float64": "Real", "Float32": "Real", "Boolean": "Boolean", "String": "String"} | {
    f"{u}Int{n}": "Integer" for u in ("", "U") for n in (8, 16, 32, 64)
}


def is_fmi3(root) -> bool:
    return (root.get("fmiVersion") or "").startswith("3")


def _elements(root) -> dict:
    """{element name: (variable element, index or None, FMI 2.0 type)} of a model description:
    FMI 2.0's scalar variables, FMI 3.0's variables with an array's entries named ``x[1]``, ``x[2]``
    ... (as the FMI 2.0 build names them), so one start-value file serves both versions."""
    out = {}
    fmi3 = (root.get("fmiVersion") or "").startswith("3")
    for sv in root.find("ModelVariables"):
        name = sv.get("name")
        if not fmi3:
            out[name] = (sv, None, next(iter(sv)).tag)
            continue
        type_ = _FMI3_AS_FMI2.get(sv.tag, sv.tag)
        dims = sv.findall("Dimension")
        if not dims:
            out[name] = (sv, None, type_)
            continue
        n = 1
        for d in dims:
            n *= int(d.get("start"))
        out.update({f"{name}[{i + 1}]": (sv, i, type_) for i in range(n)})
    return out


def _get_start(sv, fmi3: bool):
    """The start attribute's text (FMI 3.0: a String's is its ``<Start value>``)."""
    if not fmi3:
        return next(iter(sv)).get("start")
    if sv.tag == "String":
        start = sv.find("Start")
        return None if start is None else start.get("value")
    return sv.get("start")


def _put_start(sv, fmi3: bool, text: str) -> None:
    if not fmi3:
        next(iter(sv)).set("start", text)
    elif sv.tag == "String":
        from lxml import etree

        start = sv.find("Start")
        (start if start is not None else etree.SubElement(sv, "Start")).set("value", text)
    else:
        sv.set("start", text)


def _set_starts(root, values: dict, label: str) -> dict:
    """Write ``values`` as start attributes; return every start value of the description, typed.
    Names are elements (``_elements``): ``L[2]`` is an entry of FMI 3.0's array ``L``."""
    fmi3 = (root.get("fmiVersion") or "").startswith("3")
    variables = _elements(root)
    unknown = sorted(set(values) - set(variables))
    if unknown:
        raise FmuBuildError(f"{label}: no variable(s) {unknown} in the FMU; known: {sorted(variables)}")
    starts = {}
    for name, (sv, index, type_) in variables.items():
        if name in values:
            if sv.get("causality") not in ("parameter", "input"):
                raise FmuBuildError(f"{label}: {name} is a {sv.get('causality')}, not a parameter or input")
            text = _format(values[name], type_)
            if index is not None:  # one entry of an array's space-separated start
                entries = (_get_start(sv, fmi3) or "").split()
                entries[index] = text
                text = " ".join(entries)
            _put_start(sv, fmi3, text)
        start = _get_start(sv, fmi3)
        if start is not None:
            starts[name] = _parse(start if index is None else start.split()[index], type_)
    return starts


def interface_text(root) -> str:
    """``resources/ftq_interface.txt`` of the model description ``root``: the first line
    ``ftq-fmu interface 1``, then ``guid <GUID or instantiation token>``, then one line
    ``var <value reference> <type> <causality> <variability> <number of values>`` per variable, in
    FMI's own words (FMI 3.0: an array's size is the product of its dimensions)."""
    fmi3 = is_fmi3(root)
    lines = ["ftq-fmu interface 1", f"guid {root.get('instantiationToken' if fmi3 else 'guid')}"]
    for sv in root.find("ModelVariables"):
        type_ = sv.tag if fmi3 else next(iter(sv)).tag
        count = 1
        for d in sv.findall("Dimension") if fmi3 else ():
            count *= int(d.get("start"))
        causality, variability = sv.get("causality", "local"), sv.get("variability")
        if variability is None:  # FMI's defaults: continuous for Real (Float64), discrete otherwise
            variability = "continuous" if type_ in ("Real", "Float64", "Float32") else "discrete"
        lines.append(f"var {sv.get('valueReference')} {type_} {causality} {variability} {count}")
    return "\n".join(lines) + "\n"


def _guid(root) -> str:
    """A GUID (FMI 3.0: instantiationToken) that is a hash of the model description without it: it
    changes with the description."""
    from lxml import etree

    attribute = "instantiationToken" if (root.get("fmiVersion") or "").startswith("3") else "guid"
    root.set(attribute, "")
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
    from .licences import licence_texts

    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist()}
    root = etree.fromstring(entries["modelDescription.xml"])
    name = root.find("CoSimulation").get("modelIdentifier")
    platform = "binaries/x86_64-linux" if is_fmi3(root) else "binaries/linux64"  # FMI 3.0's platform tuple
    binary = f"{platform}/{name}.so"
    if native is not None:
        entries[f"{platform}/{name}.pythonfmu.so"] = entries.pop(binary)
        entries.update({f"{platform}/{f}": data for f, data in native.items()})
    entries.update(carried or {})
    if not is_fmi3(root):
        _instantiated_once(entries)
    _without_sources(root, entries)
    # only the Linux binaries: pythonfmu's Windows one was never run by this project and needs an
    # installed Python there (the FMU's description and page say: Linux x86_64)
    entries = {f: d for f, d in entries.items() if not f.startswith("binaries/") or f.startswith(f"{platform}/")}
    has_loader = f"{platform}/{name}.pythonfmu.so" in entries
    self_contained = has_loader and any(f.startswith(f"{interpreter.HOME}/lib/libpython") for f in entries)
    # a self-contained FMU needs no tool of its exporter; a light one needs an installed Python
    root.find("CoSimulation").set("needsExecutionTool", "false" if self_contained else "true")
    starts = _set_starts(root, values or {}, label or str(fmu))
    _set_default_experiment(root)
    runtime = runtime_requirements(has_loader, entries, self_contained)
    base = (root.get("description") or "").split(" Runtime: ")[0].removesuffix(".")
    root.set("description", f"{base}. {runtime}")
    root.set("instantiationToken" if is_fmi3(root) else "guid", _guid(root))
    entries["modelDescription.xml"] = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    entries[f"resources/{START_VALUES_FILE}"] = (json.dumps(starts, indent=1) + "\n").encode()
    entries[f"resources/{INTERFACE_FILE}"] = interface_text(root).encode()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for fname, data in entries.items():
            if not fname.startswith("documentation/"):
                zf.writestr(zip_entry(fname), data)
    buf.seek(0)
    md = read_model_description(buf)
    licences = licence_texts(is_fmi3(root), self_contained)
    with zipfile.ZipFile(buf, "a", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(zip_entry("documentation/index.html"), index_html(md, runtime, licences))
        for fname, data in licences.items():
            zf.writestr(zip_entry(fname), data)
    return buf.getvalue()


#: the FMI 2.0 FMU's slave script (``resources/<module>.py``), which pythonfmu's binary runs again at
#: every fmi2Instantiate (``_instantiated_once``); the slave itself is ``<module>_impl``
SLAVE_GUARD = """# pythonfmu imports this module, then runs its code again at every fmi2Instantiate (with fresh
# locals, to find the slave class) and keeps whatever classes that run defines, with a list and
# two strings per class in their MRO; it also releases one reference to this module's dict that
# it never took.  So this code defines the slave once, at import, under the name pythonfmu then
# finds (""); run again, it defines nothing and holds one more reference to the dict.  (The
# resources folder it puts in front of sys.path again is taken back by the FMU's loader.)
if "" not in globals():
    from {impl} import {cls} as _slave

    globals()[""] = _slave
    _dicts = []
else:
    _dicts.append(globals())
"""


def _instantiated_once(entries: dict[str, bytes]) -> None:
    """The FMI 2.0 slave's module moved to ``<module>_impl`` (its precompiled code with it) and
    ``SLAVE_GUARD`` in its place: 2000 instantiate/free cycles then grow a host by about 1 MB, not
    by 10 kB each (tests/test_fmu_contents.py)."""
    from .catalog import slave_class

    module = entries["resources/slavemodule.txt"].decode().strip()
    impl = f"{module}_impl"
    if f"resources/{impl}.py" in entries:  # finished before (new start values: ftq-tune --fmu)
        return
    source = entries.pop(f"resources/{module}.py")
    cls = slave_class(Path(f"resources/{module}.py"), source.decode()).name
    entries[f"resources/{impl}.py"] = source
    for name in [n for n in entries if n.startswith(f"resources/__pycache__/{module}.")]:
        entries[name.replace(f"/{module}.", f"/{impl}.", 1)] = entries.pop(name)
    guard = SLAVE_GUARD.replace("{impl}", impl).replace("{cls}", cls)
    entries[f"resources/{module}.py"] = guard.encode()


def _without_sources(root, entries: dict[str, bytes]) -> None:
    """No ``sources/``: pythonfmu up to 0.6.6 (the portable FMI 2.0 build's) and pythonfmu3 write their own C++
    sources there (pythonfmu also names them in ``<SourceFiles>``); the FMU runs the exporter's binary
    and ships no copy of its source (the FMU's ``documentation/licenses`` carry the exporter's licence)."""
    for name in [n for n in entries if n.startswith("sources/")]:
        del entries[name]
    for node in root.find("CoSimulation").findall("SourceFiles"):
        node.getparent().remove(node)


#: every FMU's DefaultExperiment: the paper's scenario (Sec. 5) lasts 40 s, and 1 ms is the step the
#: differentiator's certificate (tuning/certificate.py) and the tests hold for; a tool that runs an
#: FMU alone steps at it instead of a step of its own choosing (fmpy: about stop/500)
DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "40.0", "stepSize": "0.001"}


def _set_default_experiment(root) -> None:
    """``<DefaultExperiment>`` (``DEFAULT_EXPERIMENT``) where the schema puts it: after the
    log categories, before ``VendorAnnotations`` (FMI 2.0) or ``ModelVariables``."""
    from lxml import etree

    for old in root.findall("DefaultExperiment"):
        root.remove(old)
    de = etree.Element("DefaultExperiment", DEFAULT_EXPERIMENT)
    before = root.find("VendorAnnotations")
    if before is None:
        before = root.find("ModelVariables")
    before.addprevious(de)


#: every entry's date: an FMU's bytes depend on its content only
_ZIP_DATE = (2000, 1, 1, 0, 0, 0)


def zip_entry(name: str) -> zipfile.ZipInfo:
    """An FMU's zip entry ``name``: a folder (name ends in ``/``) or a binary (``binaries/``, a
    shared library) 0755, any other file 0644, so that an FMU unpacked by one user (``unzip``
    keeps the modes) is readable by every other; deflated, dated ``_ZIP_DATE``."""
    info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    executable = name.endswith("/") or name.startswith("binaries/") or name.endswith(".so") or ".so." in name
    kind = 0o040000 if name.endswith("/") else 0o100000
    info.external_attr = (kind | (0o755 if executable else 0o644)) << 16
    if name.endswith("/"):
        info.external_attr |= 0x10  # MS-DOS directory flag
    info.create_system = 3  # Unix: the modes above are read
    return info


def finish(
    fmu: Path,
    values: dict | None = None,
    native: dict[str, bytes] | None = None,
    label: str = "",
    carried: dict[str, bytes] | None = None,
) -> Path:
    """Rewrite ``fmu`` in place (atomically): start values, description, GUID, documentation, native
    loader, carried interpreter."""
    from sspmaster.outputs import OutputFile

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


def set_start_values(fmu: Path, values: dict) -> list[str]:
    """Make ``values`` the FMU's start values (new GUID); return fmpy's validation problems (none: ok)."""
    finish(fmu, values, label=f"start values for {Path(fmu).name}")
    return validate(fmu)


def validate(fmu: Path) -> list[str]:
    from fmpy.validation import validate_fmu

    return validate_fmu(str(fmu))
