"""Write SSD and SSV documents (SSP 1.0) and package ``.ssp`` archives."""

from __future__ import annotations

import math
import os
import re
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from lxml import etree

from .model import NS, OSP_NS, SSC_NS, SSD_NS, SSV_NS


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _type_of(value) -> str:
    if isinstance(value, bool):
        return "Boolean"
    if isinstance(value, int):
        return "Integer"
    if isinstance(value, float):
        return "Real"
    if isinstance(value, str):
        return "String"
    raise TypeError(f"cannot store {value!r} ({type(value).__name__}) in an SSV parameter set")


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"non-finite parameter value {value!r}")
        return repr(value)
    return str(value)


def ssv_document(name: str, parameters: dict, units: dict | None = None) -> bytes:
    """An ``ssv:ParameterSet`` with one typed parameter per entry (float -> Real, int -> Integer, ...)."""
    units = units or {}
    root = etree.Element(_q(SSV_NS, "ParameterSet"), nsmap={"ssv": SSV_NS, "ssc": SSC_NS}, version="1.0", name=name)
    params = etree.SubElement(root, _q(SSV_NS, "Parameters"))
    for pname, value in parameters.items():
        p = etree.SubElement(params, _q(SSV_NS, "Parameter"), name=pname)
        attrs = {"value": _fmt(value)}
        if pname in units and _type_of(value) == "Real":
            attrs["unit"] = units[pname]
        etree.SubElement(p, _q(SSV_NS, _type_of(value)), **attrs)
    text = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    return one_line_per_entry(text)


def one_line_per_entry(text: bytes) -> bytes:
    """Hand-editable layout: each ``ssv:Parameter`` and ``ssd:Connector`` with its typed child on one line."""
    return re.sub(
        rb"(<ss[dv]:(?:Parameter|Connector) [^>]*>)\n\s*(<ss[cv]:\w+[^>]*/>)\n\s*(</ss[dv]:\w+>)", rb"\1\2\3", text
    )


@dataclass
class ComponentSpec:
    name: str
    fmu: str  # file name of the FMU under resources/
    inputs: dict[str, str] = field(default_factory=dict)  # connector name -> SSP type
    outputs: dict[str, str] = field(default_factory=dict)
    parameter_sets: list[str] = field(default_factory=list)  # ssv file names under resources/


@dataclass
class SystemSpec:
    name: str
    components: list[ComponentSpec]
    connections: list[tuple[str, str, str, str]]  # (from comp, from connector, to comp, to connector)
    start_time: float = 0.0
    stop_time: float = 40.0
    step_size: float = 1e-3
    description: str = ""


def ssd_document(spec: SystemSpec) -> bytes:
    """``SystemStructure.ssd`` with typed connectors, component-level .ssv bindings, DefaultExperiment
    and the OSP fixed-step annotation libcosim reads."""
    nsmap = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_NS}
    root = etree.Element(_q(SSD_NS, "SystemStructureDescription"), nsmap=nsmap, version="1.0", name=spec.name)
    if spec.description:
        root.set("description", spec.description)
    system = etree.SubElement(root, _q(SSD_NS, "System"), name=spec.name)
    elements = etree.SubElement(system, _q(SSD_NS, "Elements"))
    for c in spec.components:
        comp = etree.SubElement(
            elements,
            _q(SSD_NS, "Component"),
            name=c.name,
            source=f"resources/{c.fmu}",
            type="application/x-fmu-sharedlibrary",
        )
        connectors = etree.SubElement(comp, _q(SSD_NS, "Connectors")) if c.inputs or c.outputs else None
        for kind, group in (("input", c.inputs), ("output", c.outputs)):
            for cname, ctype in group.items():
                el = etree.SubElement(connectors, _q(SSD_NS, "Connector"), name=cname, kind=kind)
                etree.SubElement(el, _q(SSC_NS, ctype))
        if c.parameter_sets:
            bindings = etree.SubElement(comp, _q(SSD_NS, "ParameterBindings"))
            for ssv in c.parameter_sets:
                etree.SubElement(bindings, _q(SSD_NS, "ParameterBinding"), source=f"resources/{ssv}")
    conns = etree.SubElement(system, _q(SSD_NS, "Connections")) if spec.connections else None  # the XSD: 1 or more
    for a, ac, b, bc in spec.connections:
        attrs = {"startElement": a, "startConnector": ac, "endElement": b, "endConnector": bc}
        etree.SubElement(conns, _q(SSD_NS, "Connection"), attrs)
    de = etree.SubElement(
        root, _q(SSD_NS, "DefaultExperiment"), startTime=repr(spec.start_time), stopTime=repr(spec.stop_time)
    )
    ann = etree.SubElement(
        etree.SubElement(de, _q(SSD_NS, "Annotations")), _q(SSC_NS, "Annotation"), type="com.opensimulationplatform"
    )
    alg = etree.SubElement(ann, _q(OSP_NS, "Algorithm"))
    etree.SubElement(alg, _q(OSP_NS, "FixedStepAlgorithm"), baseStepSize=repr(spec.step_size))
    return one_line_per_entry(etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True))


def write_archive(dest: Path, ssd: bytes | Path, resources: dict[str, Path], extra: dict[str, bytes] | None = None):
    """Zip ``SystemStructure.ssd`` at the root and each resource under ``resources/``; atomic replace."""
    dest = Path(dest)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")  # unique: concurrent builds
    data = ssd.read_bytes() if isinstance(ssd, Path) else ssd
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", data)
        for name, path in sorted(resources.items()):
            zf.write(path, f"resources/{name}")
        for name, blob in sorted((extra or {}).items()):
            zf.writestr(name, blob)
    os.replace(tmp, dest)
    return dest


__all__ = ["ComponentSpec", "SystemSpec", "ssd_document", "ssv_document", "write_archive", "NS"]
