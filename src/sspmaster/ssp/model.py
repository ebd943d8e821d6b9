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
    #: the step this component asks for (``osp:StepSizeHint`` in its ``com.opensimulationplatform``
    #: annotation, as libcosim reads it); None: the base step
    step_size_hint: float | None = None


@dataclass(frozen=True)
class Transformation:
    """An SSP connection transformation (SSP 1.0, 5.3.4): ``kind`` is ``linear`` (target = factor *
    source + offset), ``boolean`` or ``integer`` (a mapping table; values it does not list pass
    unchanged)."""

    kind: str
    factor: float = 1.0
    offset: float = 0.0
    mapping: tuple = ()  # ((source, target), ...)

    def apply(self, value):
        if self.kind == "linear":
            return self.factor * value + self.offset
        return dict(self.mapping).get(value, value)


@dataclass(frozen=True)
class Connection:
    """``start_element`` / ``end_element`` is None for a connector of the system itself."""

    start_element: str | None
    start_connector: str
    end_element: str | None
    end_connector: str
    transformation: Transformation | None = None
    line: int | None = None
    #: ``component.variable`` (or a system connector's name) of each end, computed once: a run of
    #: 10^5 connections asks for each several times while it loads
    start: str = field(init=False, repr=False, compare=False)
    end: str = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _ref(self.start_element, self.start_connector))
        object.__setattr__(self, "end", _ref(self.end_element, self.end_connector))

    def __str__(self) -> str:
        return f"{self.start} -> {self.end}"


def _ref(element: str | None, connector: str) -> str:
    """``component.variable``, or the bare name of a system connector."""
    return connector if element is None else f"{element}.{connector}"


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
    connectors: dict[str, Connector] = field(default_factory=dict)  # the system's own
    kind: str = "ssp"  # "fmu": a bare FMU wrapped as a one-component system
    parameter_sets: tuple[str, ...] = ()  # the names of the SSD's parameter sets, in order
