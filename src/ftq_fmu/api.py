"""``ftq_fmu.run``: the quadrotor layer over the generic runner (``ftq_fmu.cosim.run``).

It adds what this project knows: its own archives and FMUs are (re)built when missing or stale,
and the quadrotor metrics are computed when the quadrotor's columns are recorded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .cosim.algorithm import make_algorithm
from .cosim.run import CosimResult, simulate
from .metrics import MetricsAccumulator, RunMetrics
from .outputs import OutputFile
from .systems import ensure_system

#: the columns that make a run a quadrotor run
QUADROTOR_COLUMNS = ("plant.X", "plant.Y", "plant.Z", "plant.psi", "reference.X_d")
#: what the project records by default: the columns the summary (metrics.py) and the run figure
#: (plots.plot_run) read; ``variables="all"`` records every output
DEFAULT_COLUMNS = (
    *(f"plant.{n}" for n in ("X", "Y", "Z", "psi", "theta", "phi", "Vx", "Vy", "Vz")),
    *(f"reference.{c}_d" for c in ("X", "Y", "Z", "psi")),
    *(f"differentiator.{p}{c}_hat" for c in ("X", "Y", "Z", "psi") for p in ("", "d")),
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


def is_quadrotor(columns) -> bool:
    """Whether recorded columns (a list, or a TimeSeries) are a quadrotor run's."""
    return columns is not None and all(c in columns for c in QUADROTOR_COLUMNS)


def run(ssp: str | Path = "system.ssp", *, build: bool = True, keep_results: bool = True, **kwargs) -> RunResult:
    """Run an SSP system or FMU and return its results, and the quadrotor metrics where they apply.

    ``kwargs`` as for ``ftq_fmu.cosim.run.simulate``: ``parameter_set`` (the SSD's sets of that
    name, e.g. ``"noise"``; default each component's first), ``start``, ``stop``, ``step``, ``algorithm``,
    ``parameters`` (``component.variable`` or a system input, applied after the SSV bindings),
    ``output`` (CSV, also written when the run fails, up to the failure), ``variables`` (default:
    what the summary and the run figure need, ``default_columns``; ``"all"``: every output),
    ``decimation``, ``scenario``, ``overrides``, ``progress``, ``strict_inputs``,
    ``override_connections``.  ``build`` (re)builds this project's own archives and FMUs when
    missing or stale.  ``keep_results=False`` keeps no time series in memory (``results`` is None;
    they stream to ``output``; the metrics are computed as the rows arrive).  Raises ``SspError``
    for bad input and ``FmuError`` when an FMU fails; a
    failing run's partial results are in ``exc.partial`` (a ``TimeSeries``).
    """
    ssp = Path(ssp)
    if isinstance(kwargs.get("algorithm"), str):
        make_algorithm(kwargs["algorithm"])  # a bad name is an OptionError before anything is built
    output = kwargs.get("output")
    if output is not None and not isinstance(output, OutputFile):
        kwargs["output"] = OutputFile(output, "CSV output")  # checked before anything is built or run
    try:
        if build:
            ssp = ensure_system(ssp)
        if kwargs.get("variables") is None:
            kwargs["variables"] = default_columns
        acc = MetricsAccumulator()
        res = simulate(ssp, keep=keep_results, consumers=[acc.update], **kwargs)
    finally:
        if isinstance(kwargs.get("output"), OutputFile):
            kwargs["output"].discard()  # a no-op once the run committed it
    return RunResult(**vars(res), metrics=acc.result() if is_quadrotor(res.columns) else None)
