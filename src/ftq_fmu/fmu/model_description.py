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
- **Documentation**: ``documentation/index.html`` (``documentation.py``).
"""

from __future__ import annotations

import hashlib
import json
import uuid
import zipfile
from pathlib import Path

from ._runtime import START_VALUES_FILE  # read by slave_base.py inside the FMU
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


def set_start_values(fmu: Path, values: dict) -> list[str]:
    """Make ``values`` the FMU's start values (new GUID); return fmpy's validation problems (none: ok)."""
    finish(fmu, values, label=f"start values for {Path(fmu).name}")
    return validate(fmu)


def validate(fmu: Path) -> list[str]:
    from fmpy.validation import validate_fmu

    return validate_fmu(str(fmu))
