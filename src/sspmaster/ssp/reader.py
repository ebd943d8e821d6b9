"""Read an SSP: an ``.ssp`` archive or a folder holding ``SystemStructure.ssd``.

``open_package`` gives the folder (extracting an archive safely into a temporary folder that is
removed afterwards); ``load_system`` parses and checks the SSD and its parameter sets without
looking inside the FMUs.  Checks made here: XML well-formedness (no DTDs), the SSP 1.0 XSDs,
duplicate component names, component sources that exist in the package, connections between
declared connectors of existing components or of the system itself, with compatible kinds and
types (``compatible``), inputs connected at most once, transformations that fit the connector
types, parameter values of the declared type that are finite.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import Path

from ..errors import SspError
from .archive import extracted
from .bulk import paused_gc
from .model import (
    NS,
    SSC_NS,
    SSV_NS,
    Component,
    Connection,
    Connector,
    DefaultExperiment,
    Parameter,
    System,
    Transformation,
)
from .xmlsafe import parse_file, validate

SSD_NAME = "SystemStructure.ssd"
SOURCE_KINDS = ("output", "inout", "parameter", "calculatedParameter")
SINK_KINDS = ("input", "inout", "parameter")


@contextmanager
def open_package(path: str | Path):
    """Yield the folder of an SSP given as an archive or as a folder."""
    path = Path(path)
    if not path.exists():
        raise SspError("no such file or folder", str(path))
    if path.is_dir():
        yield path
        return
    with extracted(path, prefix="sspmaster_ssp_") as root:
        yield root


def _inside(root: Path, rel: str, what: str, where: str) -> Path:
    """``root/rel`` if it is an existing file inside the package, else SspError naming ``what``."""
    path = (root / rel).resolve()
    if root.resolve() not in path.parents:
        raise SspError(f"{what} {rel!r} lies outside the package", where)
    if not path.is_file():
        raise SspError(f"{what} {rel!r} not found in the package", where)
    return path


def _line(el) -> int | None:
    return getattr(el, "sourceline", None)


def _float(text: str | None, what: str, where: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise SspError(f"{what} = {text!r} is not a number", where) from None
    if not math.isfinite(value):
        raise SspError(f"{what} = {text!r} is not finite", where)
    return value


INT_MIN, INT_MAX = -(2**31), 2**31 - 1  # fmi2Integer is a C int


def parse_value(type_: str, text: str | None, where: str):
    """The Python value of an ssv value attribute of the given SSP type."""
    if type_ == "Real":
        return _float(text, "value", where)
    if type_ in ("Integer", "Enumeration"):
        try:
            value = int(text)
        except (TypeError, ValueError):
            raise SspError(f"{type_} value {text!r} is not an integer", where) from None
        if not INT_MIN <= value <= INT_MAX:
            raise SspError(f"{type_} value {text!r} is outside the range of an FMI Integer (32 bits)", where)
        return value
    if type_ == "Boolean":
        if text in ("true", "1"):
            return True
        if text in ("false", "0"):
            return False
        raise SspError(f"Boolean value {text!r} is not true/false", where)
    if text is None:
        raise SspError("String parameter has no value", where)
    return text


def read_parameter_set(root_el, label: str) -> list[Parameter]:
    """Parameters of an ``ssv:ParameterSet`` element (already schema-validated)."""
    out = []
    for p in root_el.iterfind("ssv:Parameters/ssv:Parameter", NS):
        name = p.get("name")
        where = f"{label}:{_line(p)} (ssv:Parameter {name!r})"
        typed = [c for c in p if isinstance(c.tag, str) and c.tag.startswith(f"{{{SSV_NS}}}")]
        if len(typed) != 1:
            raise SspError("parameter needs exactly one typed value", where)
        type_ = typed[0].tag.split("}")[1]
        out.append(Parameter(name, type_, parse_value(type_, typed[0].get("value"), where), where))
    return out


def ssv_name(path: Path) -> str | None:
    """The ``name`` attribute of the parameter set in ``path``."""
    return parse_file(path, str(path)).getroot().get("name")


def read_ssv(path: Path, label: str) -> list[Parameter]:
    tree = parse_file(path, label)
    validate(tree, "ssv", label)
    return read_parameter_set(tree.getroot(), label)


def _bindings(owner, root: Path, ssd_label: str) -> list[tuple[str, list[tuple[str, Parameter]]]]:
    """(set name, [(prefixed name, parameter)]) of each ParameterBinding of a component or system, in order."""
    out = []
    for b in owner.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        prefix = b.get("prefix", "")
        where = f"{ssd_label}:{_line(b)}"
        btype = b.get("type", "application/x-ssp-parameter-set")
        if btype != "application/x-ssp-parameter-set":
            raise SspError(f"unsupported parameter binding type {btype!r}", where)
        if b.find("ssd:ParameterMapping", NS) is not None:
            raise SspError("ParameterMapping is not supported; bind names directly", where)
        src = b.get("source")
        inline = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
        if src:
            path = _inside(root, src, "parameter source", where)
            tree = parse_file(path, src)
            validate(tree, "ssv", src)
            set_el = tree.getroot()
            params = read_parameter_set(set_el, src)
        elif inline is not None:
            set_el = inline
            params = read_parameter_set(inline, f"{ssd_label} (inline ParameterValues at line {_line(b)})")
        else:
            raise SspError("ParameterBinding has neither a source nor inline ParameterValues", where)
        out.append((set_el.get("name") or "", [(prefix + p.name, p) for p in params]))
    return out


def select_sets(bindings, choice: str | None) -> list[tuple[str, Parameter]]:
    """The parameters an owner's bindings give for the chosen parameter set (libcosim's and ecos's
    convention): ``None`` takes the set of the owner's first binding, a name takes every binding
    whose set has that name (an owner with none keeps its FMU's start values).  Within the
    selection, later bindings take priority (SSP 1.0, 5.3.3)."""
    if not bindings:
        return []
    name = bindings[0][0] if choice is None else choice
    return [item for set_name, params in bindings if set_name == name for item in params]


_SSC = f"{{{SSC_NS}}}"


def _connector(el, label: str) -> Connector:
    """The connector ``el``; its type is its first child where that is ssc:Real, ssc:Integer, ...
    (the schema puts the type first, before ssd:ConnectorGeometry and ssc:Annotations)."""
    type_ = None
    for c in el:
        tag = c.tag
        if isinstance(tag, str):
            if tag.startswith(_SSC) and tag[len(_SSC) :] != "Annotations":
                type_ = tag[len(_SSC) :]
            break
    return Connector(el.get("name"), el.get("kind"), type_, el.sourceline)


#: where libcosim reads its extensions: the base step (DefaultExperiment), a component's step (StepSizeHint)
_OSP_ANNOTATION = "ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']"


def _experiment(root_el, label: str) -> DefaultExperiment:
    de = root_el.find("ssd:DefaultExperiment", NS)
    if de is None:
        return DefaultExperiment()
    where = f"{label}:{_line(de)} (ssd:DefaultExperiment)"
    start = _float(de.get("startTime", "0"), "startTime", where)
    stop = _float(de.get("stopTime"), "stopTime", where) if de.get("stopTime") is not None else None
    step = None
    for fs in de.iterfind(f"{_OSP_ANNOTATION}/osp:Algorithm/osp:FixedStepAlgorithm", NS):
        step = _float(fs.get("baseStepSize"), "baseStepSize", f"{label}:{_line(fs)} (osp:FixedStepAlgorithm)")
    return DefaultExperiment(start, stop, step)


def load_system(root: str | Path, ssd_name: str = SSD_NAME, parameter_set: str | None = None) -> System:
    """Parse and check the SSD in the package folder ``root``; apply the parameter sets named
    ``parameter_set`` (default: each component's first, ``select_sets``)."""
    with paused_gc():
        return _load_system(Path(root), ssd_name, parameter_set)


def _load_system(root: Path, ssd_name: str, parameter_set: str | None) -> System:
    label = ssd_name
    path = root / ssd_name
    if not path.is_file():
        raise SspError(f"no {ssd_name} at the root of the package", str(root))
    tree = parse_file(path, label)
    validate(tree, "ssd", label)
    top = tree.getroot()
    sys_el = top.find("ssd:System", NS)
    components: dict[str, Component] = {}
    set_names: list[str] = []
    for el in sys_el.iterfind("ssd:Elements/*", NS):
        tag = el.tag.split("}")[1]
        where = f"{label}:{_line(el)}"
        if tag != "Component":
            raise SspError(f"nested ssd:{tag} elements are not supported", where)
        name = el.get("name")
        if name in components:
            raise SspError(f"duplicate component name {name!r}", where)
        ctype = el.get("type", "application/x-fmu-sharedlibrary")
        if ctype != "application/x-fmu-sharedlibrary":
            raise SspError(f"component {name!r} has unsupported type {ctype!r}", where)
        src = el.get("source")
        fmu = _inside(root, src, f"component {name!r}: source", where)
        comp = Component(name, src, fmu, line=_line(el))
        for hint in el.iterfind(
            "ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']/osp:StepSizeHint", NS
        ):
            hwhere = f"{label}:{_line(hint)} (component {name!r}, osp:StepSizeHint)"
            comp.step_size_hint = _float(hint.get("value"), "value", hwhere)
            if not (math.isfinite(comp.step_size_hint) and comp.step_size_hint > 0):
                raise SspError(f"step size hint {comp.step_size_hint!r} must be a positive number", hwhere)
        for c in el.iterfind("ssd:Connectors/ssd:Connector", NS):
            conn = _connector(c, label)
            if conn.name in comp.connectors:
                raise SspError(f"component {name!r}: duplicate connector {conn.name!r}", f"{label}:{conn.line}")
            comp.connectors[conn.name] = conn
        comp_bindings = _bindings(el, root, label)
        set_names.extend(n for n, _ in comp_bindings)
        for pname, p in select_sets(comp_bindings, parameter_set):
            comp.parameters[pname] = p
        components[name] = comp
    sys_bindings = _bindings(sys_el, root, label)
    set_names.extend(n for n, _ in sys_bindings)
    if parameter_set is not None and parameter_set not in set_names:
        known = ", ".join(dict.fromkeys(set_names)) or "none"
        raise SspError(f"no parameter set named {parameter_set!r}; the system has: {known}", label)
    for pname, p in select_sets(sys_bindings, parameter_set):
        cname, _, var = pname.partition(".")
        if cname not in components or not var:
            raise SspError(f"system-level parameter {pname!r} names no component (use prefix 'name.')", p.source)
        components[cname].parameters[var] = p
    system_connectors: dict[str, Connector] = {}
    for c in sys_el.iterfind("ssd:Connectors/ssd:Connector", NS):
        conn = _connector(c, label)
        if conn.kind not in ("input", "output", "parameter"):
            raise SspError(
                f"system connector {conn.name!r} has kind {conn.kind}; input, output or parameter are supported",
                f"{label}:{conn.line}",
            )
        if conn.name in system_connectors or "." in conn.name:
            raise SspError(f"system connector {conn.name!r} is duplicate or contains a '.'", f"{label}:{conn.line}")
        system_connectors[conn.name] = conn
    connections = _connections(sys_el, components, system_connectors, label)
    system = System(sys_el.get("name"), path, components, connections, _experiment(top, label), system_connectors)
    system.parameter_sets = tuple(dict.fromkeys(set_names))
    return system


def _transformation(el, where: str) -> Transformation | None:
    """The connection's transformation element (SSP 1.0 ssc:GTransformationChoice), if any."""
    found = [t for t in el if isinstance(t.tag, str) and t.tag.startswith(f"{{{SSC_NS}}}")]
    if not found:
        return None
    t = found[0]
    kind = t.tag.split("}")[1]
    if kind == "LinearTransformation":
        return Transformation(
            "linear", _float(t.get("factor", "1"), "factor", where), _float(t.get("offset", "0"), "offset", where)
        )
    if kind in ("BooleanMappingTransformation", "IntegerMappingTransformation"):
        type_ = "Boolean" if kind.startswith("Boolean") else "Integer"
        entries = tuple(
            (parse_value(type_, e.get("source"), where), parse_value(type_, e.get("target"), where))
            for e in t.iterfind("ssc:MapEntry", NS)
        )
        return Transformation(type_.lower(), mapping=entries)
    raise SspError(f"transformation ssc:{kind} is not supported (linear, boolean and integer mappings are)", where)


_NORMAL = {"Enumeration": "Integer"}


def compatible(source: str | None, target: str | None) -> bool:
    """Connector types a connection may join: equal types, Enumeration as Integer, and Integer -> Real
    (SSP 1.0, 5.3.4: an integer source converts to a real target).  None: not known yet."""
    a, b = _NORMAL.get(source, source), _NORMAL.get(target, target)
    return a is None or b is None or a == b or (a, b) == ("Integer", "Real")


def check_connection_types(c: Connection, source: str | None, target: str | None, where: str) -> None:
    """The one rule for a connection's types, with its transformation; the reader applies it to the
    types the SSD declares, the execution to the types the FMUs give (None: not known yet)."""
    if not compatible(source, target):
        raise SspError(f"type mismatch: {source} {c.start} -> {target} {c.end} (only Integer -> Real converts)", where)
    tr = c.transformation
    if tr is None:
        return
    if tr.kind == "linear" and _NORMAL.get(target, target) not in (None, "Real"):
        raise SspError(f"ssc:LinearTransformation needs a Real target, {c.end} is {target}", where)
    need = tr.kind.capitalize()
    if tr.kind != "linear" and any(t is not None and _NORMAL.get(t, t) != need for t in (source, target)):
        raise SspError(f"a {tr.kind} mapping needs {need} connectors, not {source} -> {target}", where)


def _end(el, side: str, components, system_connectors, where) -> Connector:
    """The connector at one end (``side``: start or end) of the connection ``el``; seen from inside,
    a system input is a source and a system output a sink."""
    cname, conn = el.get(f"{side}Element"), el.get(f"{side}Connector")
    if cname is None:
        c = system_connectors.get(conn)
        if c is None:
            raise SspError(
                f"connection names system connector {conn!r}, which the system does not declare "
                "(ssd:System/ssd:Connectors)",
                where(),
            )
        return Connector(c.name, {"input": "output", "output": "input"}.get(c.kind, c.kind), c.type, c.line)
    comp = components.get(cname)
    if comp is None:
        raise SspError(f"connection names unknown component {cname!r}", where())
    c = comp.connectors.get(conn)
    if c is None:
        raise SspError(f"component {cname!r} has no connector {conn!r} (declare it in ssd:Connectors)", where())
    return c


def _connections(sys_el, components, system_connectors, label) -> list[Connection]:
    out: list[Connection] = []
    sinks: dict[str, Connection] = {}
    for el in sys_el.iterfind("ssd:Connections/ssd:Connection", NS):
        line = el.sourceline

        def where(line=line) -> str:  # formatted only for a message: 10^5 connections load in seconds
            return f"{label}:{line}"

        start = _end(el, "start", components, system_connectors, where)
        end = _end(el, "end", components, system_connectors, where)
        start_el, end_el = el.get("startElement"), el.get("endElement")
        if start.kind not in SOURCE_KINDS:
            raise SspError(f"connection starts at {start.kind} connector {start_el or 'system'}.{start.name}", where())
        if end.kind not in SINK_KINDS:
            raise SspError(f"connection ends at {end.kind} connector {end_el or 'system'}.{end.name}", where())
        transformation = _transformation(el, where()) if len(el) else None
        conn = Connection(start_el, start.name, end_el, end.name, transformation, line)
        if start.type != end.type or transformation is not None:
            check_connection_types(conn, start.type, end.type, where())
        previous = sinks.get(conn.end)
        if previous is not None:
            raise SspError(f"input {conn.end} is connected twice (also at line {previous.line})", where())
        sinks[conn.end] = conn
        out.append(conn)
    return out
