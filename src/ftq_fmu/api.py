"""``ftq_fmu.run``: the quadrotor layer over the generic runner (``sspmaster.run``).

It adds what this project knows: its own archives and FMUs are (re)built when missing or stale,
and the quadrotor metrics are computed when the quadrotor's columns are recorded.

**Roles.** The metrics, the run figure and the default recording name the quadrotor's parts by
role (``plant.X``, ``reference.X_d``, ``differentiator.X_hat``, ``controller.u1``).  Which
component plays a role is read from the system: the component whose FMU is the project's FMU of
that role (``ROLES``, by model identifier), whatever the SSD calls it; so a system that names its
plant ``quad`` keeps its metrics and figures (``component_roles``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sspmaster.algorithm import make_algorithm
from sspmaster.outputs import OutputFile
from sspmaster.run import CosimResult, open_model, run_system, scheduled

from .core.channels import CHANNELS
from .core.channels import NAMES as CHANNEL_NAMES
from .fmu.catalog import SPECS, STEP_COSTS
from .metrics import MetricsAccumulator, RunMetrics
from .systems import ensure_system

#: the role each of the project's FMUs plays (by model identifier), as its slave class declares it
ROLES = {spec.name: spec.role for spec in SPECS.values() if spec.role}
#: the columns that make a run a quadrotor run
QUADROTOR_COLUMNS = ("plant.X", "plant.Y", "plant.Z", "plant.psi", "reference.X_d")
#: what the project records by default: the columns the summary (metrics.py) and the run figure
#: (plots.plot_run) read; ``variables="all"`` records every output
DEFAULT_COLUMNS = (
    *(f"plant.{n}" for n in (*CHANNEL_NAMES, "theta", "phi", *(c.rate for c in CHANNELS if c.rate))),
    *(f"reference.{c}_d" for c in CHANNEL_NAMES),
    *(f"differentiator.{n}" for c in CHANNELS for n in c.names("_hat", 1)),
    "differentiator.T_max",
    *(f"controller.u{i}" for i in range(1, 5)),
)


def default_columns(names: list[str]) -> list[str]:
    """The default recording: ``DEFAULT_COLUMNS`` that the model has, or everything for other models."""
    if not all(c in names for c in QUADROTOR_COLUMNS):
        return names
    return [c for c in DEFAULT_COLUMNS if c in names]


@dataclass
class RunResult(CosimResult):
    metrics: RunMetrics | None = None
    roles: dict[str, str] | None = None  # {role: component name} (``component_roles``)

    def by_role(self):
        """The recorded results with their columns named by role (``plant.X``, ...), for the figures."""
        return renamed(self.results, {v: k for k, v in (self.roles or {}).items()})


def is_quadrotor(columns) -> bool:
    """Whether recorded columns (a list, or a TimeSeries), named by role, are a quadrotor run's."""
    return columns is not None and all(c in columns for c in QUADROTOR_COLUMNS)


def component_roles(system) -> dict[str, str]:
    """{role: component name} of a loaded ``System``: each component whose FMU is one of the
    project's (``ROLES``, by model identifier) plays that FMU's role (the first such component)."""
    roles: dict[str, str] = {}
    for name, comp in system.components.items():
        role = ROLES.get(model_identifier(comp.fmu_path))
        if role is not None:
            roles.setdefault(role, name)
    return roles


def model_identifier(fmu: Path) -> str | None:
    """The co-simulation model identifier of an FMU, read from the start of its model description
    only (the element comes before the variables): cheap and safe whatever follows."""
    import zipfile

    from lxml import etree

    try:
        with zipfile.ZipFile(fmu) as zf, zf.open("modelDescription.xml") as md:
            for _, el in etree.iterparse(md, events=("start",), resolve_entities=False, no_network=True):
                if el.tag == "CoSimulation":
                    return el.get("modelIdentifier")
                if el.tag == "ModelVariables":
                    return None
    except (OSError, KeyError, zipfile.BadZipFile, etree.XMLSyntaxError):
        return None
    return None


def _rename(name: str, mapping: dict[str, str]) -> str:
    component, sep, var = name.partition(".")
    return f"{mapping.get(component, component)}{sep}{var}" if sep else name


def renamed(ts, mapping: dict[str, str]):
    """A ``TimeSeries`` with each ``component.`` prefix in ``mapping`` replaced (the data shared)."""
    from sspmaster.timeseries import TimeSeries

    if ts is None or not mapping:
        return ts
    columns = [_rename(c, mapping) for c in ts.columns]
    return TimeSeries(columns, ts.data, ts.error, ts.types, {_rename(k, mapping): v for k, v in ts.text.items()})


def run(ssp: str | Path = "system.ssp", *, build: bool = True, keep_results: bool = True, **kwargs) -> RunResult:
    """Run an SSP system or FMU and return its results, and the quadrotor metrics where they apply.

    ``kwargs`` as for ``sspmaster.run.simulate``: ``parameter_set`` (the SSD's sets of that
    name, e.g. ``"noise"``; default each component's first), ``start``, ``stop``, ``step``, ``algorithm``,
    ``parameters`` (``component.variable`` or a system input, applied after the SSV bindings),
    ``output`` (CSV, also written when the run fails, up to the failure), ``variables`` (default:
    what the summary and the run figure need, ``default_columns``; ``"all"``: every output),
    ``threads`` (step components at once where their FMUs allow: ``sspmaster.stepper``; which get
    interpreters of their own is chosen from ``step_costs``, default ``fmu.catalog.STEP_COSTS``),
    ``decimation``, ``scenario``, ``overrides``, ``progress``, ``strict_inputs``,
    ``override_connections``.  ``build`` (re)builds this project's own archives and FMUs when
    missing or stale.  ``keep_results=False`` keeps no time series in memory (``results`` is None;
    they stream to ``output``; the metrics are computed as the rows arrive).  Raises ``SspError``
    for bad input and ``FmuError`` when an FMU fails; a
    failing run's partial results are in ``exc.partial`` (a ``TimeSeries``).
    """
    ssp = Path(ssp)
    kwargs.setdefault("step_costs", STEP_COSTS)  # what threads choose interpreters of their own from
    if isinstance(kwargs.get("algorithm"), str):  # a bad name is an OptionError before anything is built
        make_algorithm(kwargs["algorithm"], kwargs.get("threads", 1))
    output = kwargs.get("output")
    if output is not None and not isinstance(output, OutputFile):
        kwargs["output"] = OutputFile(output, "CSV output")  # checked before anything is built or run
    try:
        if build:
            ssp = ensure_system(ssp)
        manipulators = scheduled(kwargs.pop("scenario", None), kwargs.pop("overrides", None))
        with open_model(ssp, kwargs.pop("parameter_set", None), kwargs.pop("limits", None)) as system:
            roles = component_roles(system)
            to_role = {name: role for role, name in roles.items()}
            if kwargs.get("variables") is None:  # the default recording, by role, in the system's names
                kwargs["variables"] = lambda names: [
                    _rename(c, roles) for c in default_columns([_rename(n, to_role) for n in names])
                ]
            acc = MetricsAccumulator()
            consume = [lambda block: acc.update(renamed(block, to_role))]
            res = run_system(
                system,
                manipulators=manipulators,
                keep=keep_results,
                consumers=consume,
                checkpointed={"metrics": acc},  # a resumed run's summary is the whole run's
                **kwargs,
            )
    finally:
        if isinstance(kwargs.get("output"), OutputFile):
            kwargs["output"].discard()  # a no-op once the run committed it
    quadrotor = res.columns is not None and is_quadrotor([_rename(c, to_role) for c in res.columns])
    return RunResult(**vars(res), metrics=acc.result() if quadrotor else None, roles=roles)
