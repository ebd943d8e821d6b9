"""A wide SSP system: component ``a`` (n Real outputs ``y<i>``) feeds component ``b`` (n Real inputs
``u<i>``), one connection per pair: 10^5 connections at n = 10^5.  Used by tests/test_faults.py (with
the pythonfmu test FMUs ``tests/fmus/ftq_wide_*_slave.py``) and benchmarks/wide.py (with FMUs that
hold only a model description: loading instantiates nothing)."""

from __future__ import annotations

import zipfile
from pathlib import Path

SSD_HEAD = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
    'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" name="wide" version="1.0">\n'
    '<ssd:System name="wide">\n<ssd:Elements>\n'
)


def write_ssp(dest: Path, n: int, source_fmu: Path, sink_fmu: Path, stop: float = 1.0, step: float = 0.1) -> Path:
    """The archive ``dest`` of the wide system, with the two FMUs as its resources."""

    def connectors(prefix: str, kind: str) -> str:
        return "".join(
            f'<ssd:Connector name="{prefix}{i}" kind="{kind}"><ssc:Real/></ssd:Connector>\n' for i in range(n)
        )

    parts = [
        SSD_HEAD,
        f'<ssd:Component name="a" source="resources/{source_fmu.name}"><ssd:Connectors>\n',
        connectors("y", "output"),
        "</ssd:Connectors></ssd:Component>\n",
        f'<ssd:Component name="b" source="resources/{sink_fmu.name}"><ssd:Connectors>\n',
        connectors("u", "input"),
        "</ssd:Connectors></ssd:Component>\n</ssd:Elements>\n<ssd:Connections>\n",
        "".join(
            f'<ssd:Connection startElement="a" startConnector="y{i}" endElement="b" endConnector="u{i}"/>\n'
            for i in range(n)
        ),
        "</ssd:Connections>\n</ssd:System>\n",
        f'<ssd:DefaultExperiment startTime="0" stopTime="{stop}"><ssd:Annotations>'
        '<ssc:Annotation type="com.opensimulationplatform"><osp:Algorithm '
        'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations">'
        f'<osp:FixedStepAlgorithm baseStepSize="{step}"/></osp:Algorithm></ssc:Annotation>'
        "</ssd:Annotations></ssd:DefaultExperiment>\n",
        "</ssd:SystemStructureDescription>\n",
    ]
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", "".join(parts))
        for fmu in (source_fmu, sink_fmu):
            zf.write(fmu, f"resources/{fmu.name}")
    return dest


def description_fmu(dest: Path, n: int, causality: str) -> Path:
    """An FMU ``dest`` that holds only a model description: n Real variables ``y<i>`` (outputs) or
    ``u<i>`` (inputs), enough to load a system, not to instantiate it."""
    name = dest.stem
    prefix = "y" if causality == "output" else "u"
    attrs = ' initial="calculated"' if causality == "output" else ""
    start = ' start="0"' if causality == "input" else ""
    variables = "".join(
        f'<ScalarVariable name="{prefix}{i}" valueReference="{i}" causality="{causality}" '
        f'variability="continuous"{attrs}><Real{start}/></ScalarVariable>\n'
        for i in range(n)
    )
    if causality == "output":
        unknowns = "".join(f'<Unknown index="{i + 1}" dependencies=""/>' for i in range(n))
        structure = (
            f"<ModelStructure><Outputs>{unknowns}</Outputs>"
            f"<InitialUnknowns>{unknowns}</InitialUnknowns></ModelStructure>"
        )
    else:
        structure = "<ModelStructure/>"
    xml = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{{{name}}}" variableNamingConvention="flat">\n'
        f'<CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"/>\n'
        f"<ModelVariables>\n{variables}</ModelVariables>\n{structure}\n</fmiModelDescription>\n"
    )
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("modelDescription.xml", xml)
    return dest
