"""The parts of an SSP system the master needs, as plain dataclasses."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
NS = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_NS}
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")


@dataclass(frozen=True)
class Connector:
    name: str
    kind: str  # input, output, parameter, calculatedParameter, inout
    type: str | None  # Real, Integer, Boolean, String, Enumeration, or None (untyped)
    line: int | None = None


@dataclass(frozen=True)
class Parameter:
    """One value bound to a component variable, with where it came from."""

    name: str
    type: str
    value: object
    source: str  # file and line of the ssv:Parameter, or the inline binding


@dataclass
class Component:
    name: str
    source: str  # archive-relative path of the FMU
    fmu_path: Path  # extracted location
    connectors: dict[str, Connector] = field(default_factory=dict)
    parameters: dict[str, Parameter] = field(default_factory=dict)
    line: int | None = None


@dataclass(frozen=True)
class Connection:
    start_element: str
    start_connector: str
    end_element: str
    end_connector: str
    factor: float = 1.0
    offset: float = 0.0
    line: int | None = None

    def __str__(self) -> str:
        return f"{self.start_element}.{self.start_connector} -> {self.end_element}.{self.end_connector}"


@dataclass(frozen=True)
class DefaultExperiment:
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float | None = None  # from the OSP FixedStepAlgorithm annotation


@dataclass
class System:
    name: str
    ssd_path: Path
    components: dict[str, Component]
    connections: list[Connection]
    experiment: DefaultExperiment
