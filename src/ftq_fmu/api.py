"""``ftq_fmu.run``: run an SSP system with the project's master and get named results back."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .cosim.execution import Execution
from .cosim.manipulators import ScheduledOverride, load_scenario
from .cosim.observers import ProgressObserver, Recorder
from .metrics import RunMetrics, run_metrics
from .ssp.reader import load_system, open_package
from .systems import ensure_system
from .timeseries import TimeSeries


@dataclass
class RunResult:
    results: TimeSeries
    metrics: RunMetrics
    wall_time: float
    n_steps: int
    step: float
    algorithm: str
    unconnected_inputs: list[str]

    def __getitem__(self, name: str):
        return self.results[name]


def run(
    ssp: str | Path = "system.ssp",
    *,
    start: float | None = None,
    stop: float | None = None,
    step: float | None = None,
    algorithm: str = "jacobi",
    parameters: dict | None = None,
    output: str | Path | None = None,
    variables: list[str] | None = None,
    decimation: int = 1,
    scenario: str | Path | None = None,
    overrides: list[ScheduledOverride] | None = None,
    progress: bool = False,
    build: bool = True,
    strict_inputs: bool = False,
) -> RunResult:
    """Run the SSP (archive or folder) and return its results and summary metrics.

    ``parameters`` maps ``component.variable`` to values applied after the SSV bindings; ``output``
    writes the recorded outputs as CSV (also when the run fails, up to the failure); ``build``
    (re)builds this project's own archives and FMUs when missing or stale; inputs that nothing feeds
    keep their start values (listed in ``unconnected_inputs``) unless ``strict_inputs`` makes that an error.
    Raises ``SspError`` for bad input and ``FmuError`` when an FMU fails; a failing run's
    partial results are in ``exc.partial`` (a ``TimeSeries``).
    """
    ssp = Path(ssp)
    if build:
        ssp = ensure_system(ssp)
    manipulators = list(overrides or [])
    if scenario:
        manipulators += load_scenario(scenario)
    recorder = Recorder(variables, decimation, output)
    observers = [recorder] + ([ProgressObserver()] if progress else [])
    with open_package(ssp) as root:
        system = load_system(root)
        ex = Execution(system, start=start, stop=stop, step=step, algorithm=algorithm, parameters=parameters,
                       observers=observers, manipulators=manipulators, strict_inputs=strict_inputs)  # fmt: skip
        try:
            ex.run()
        except Exception as exc:
            exc.partial = recorder.result  # type: ignore[attr-defined]
            raise
    ts = recorder.result
    return RunResult(ts, run_metrics(ts), ex.wall_time, ex.n_steps, ex.h, ex.algorithm.name, ex.unconnected_inputs)
