"""Check SSD and SSV sources against the FMUs they name, before an archive is built.

Every connector must be a variable of its component's FMU with a matching causality and type, and
every parameter of every set a component binds (all sets, not only the one a run chooses) must be
a parameter or an input of that FMU, of the parameter's type.  A mistake is an ``SspError`` that
names the file and line and suggests the closest names.
"""

from __future__ import annotations

import difflib
from pathlib import Path

from ..errors import SspError
from .model import NS
from .reader import _connector, read_ssv
from .xmlsafe import parse_file, validate

_CAUSALITY = {"input": ("input",), "output": ("output",), "parameter": ("parameter",), "inout": ("input", "output")}
_SETTABLE = ("parameter", "input")
_NORMAL = {"Enumeration": "Integer"}


def _hint(name: str, known) -> str:
    close = difflib.get_close_matches(name, list(known), n=3)
    return f"; did you mean {', '.join(close)}?" if close else ""


def _variables(fmu: Path) -> dict[str, tuple[str, str]]:
    """{name: (causality, type)} of an FMU's model variables."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu), validate=False)
    return {v.name: (v.causality, v.type) for v in md.modelVariables}


def check_against_fmus(ssd: Path, fmus: dict[str, Path], ssvs: dict[str, Path]) -> None:
    """``fmus``/``ssvs``: the files the SSD names under ``resources/``, by that name."""
    label = ssd.name
    tree = parse_file(ssd, label)
    validate(tree, "ssd", label)
    sets = {name: read_ssv(path, name) for name, path in ssvs.items()}
    for comp in tree.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        cname, source = comp.get("name"), comp.get("source", "").removeprefix("resources/")
        where = f"{label}:{comp.sourceline} (component {cname!r})"
        if source not in fmus or not Path(fmus[source]).is_file():
            raise SspError(f"its FMU {source!r} is missing", where)
        variables = _variables(fmus[source])
        for c in comp.iterfind("ssd:Connectors/ssd:Connector", NS):
            conn = _connector(c, label)
            at = f"{label}:{conn.line} (connector {cname}.{conn.name})"
            if conn.name not in variables:
                raise SspError(f"{source} has no variable {conn.name!r}{_hint(conn.name, variables)}", at)
            causality, type_ = variables[conn.name]
            if causality not in _CAUSALITY.get(conn.kind, (conn.kind,)):
                raise SspError(f"declared {conn.kind}, but {source} declares {conn.name} as {causality}", at)
            if conn.type is not None and _NORMAL.get(conn.type, conn.type) != _NORMAL.get(type_, type_):
                raise SspError(f"declared {conn.type}, but {source} declares {conn.name} as {type_}", at)
        for b in comp.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            ssv = (b.get("source") or "").removeprefix("resources/")
            prefix = b.get("prefix", "")
            for p in sets.get(ssv, []):
                name = prefix + p.name
                if name not in variables:
                    raise SspError(
                        f"{source} (component {cname!r}) has no variable {name!r}{_hint(name, variables)}", p.source
                    )
                causality, type_ = variables[name]
                if causality not in _SETTABLE:
                    raise SspError(
                        f"{source}'s {name} is an {causality}: only parameters and inputs can be set", p.source
                    )
                if _NORMAL.get(p.type, p.type) != _NORMAL.get(type_, type_):
                    raise SspError(f"a {p.type} value for {source}'s {type_} variable {name}", p.source)
