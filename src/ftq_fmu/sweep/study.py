"""What a sweep runs and measures: the engine's one parameter.

The sweep engine (``engine``, ``runner``, ``executors``, ``spec``, ``store``) knows SSPs, FMUs and
the generic master, and nothing of any model.  A ``Study`` tells it how to find the base model,
which FMU parameters a case sets, and what a finished run's row records.  Its functions are
module-level functions, so a study travels to process-pool and Dask workers by name.

``GENERIC`` (used by ``python -m ftq_fmu.sweep``) sets the swept values as they are and records how
far each run got; the quadrotor's study is ``ftq_fmu.studies.QUADROTOR``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from .spec import is_experiment


def swept_parameters(options: dict, params: dict) -> dict:
    """A case's FMU parameters: its swept values, without ``step``, ``stop`` and ``step_size.*`` (the
    engine's own)."""
    return {k: v for k, v in params.items() if not is_experiment(k)}


def no_metrics(results, options: dict) -> dict:
    return {}


def as_given(spec) -> Path:
    """The base model where the spec says: absolute, or relative to the spec file's folder."""
    return spec.base_path()


@dataclass(frozen=True)
class Study:
    """``metrics(results, options) -> {name: value}`` for the names in ``metric_names``;
    ``case_parameters(options, params) -> {component.variable: value}``; ``resolve(spec) -> Path``
    finds (and may build) the base model, on the client only; ``options``: the study's own keys
    of a spec file, with their defaults."""

    name: str = "generic"
    metric_names: tuple[str, ...] = ()
    metrics: Callable = no_metrics
    case_parameters: Callable = swept_parameters
    resolve: Callable = as_given
    options: dict = field(default_factory=dict)
    summary_columns: tuple[str, ...] = ()
    plot_metrics: tuple[str, ...] = ("sim_time",)
    failed: dict = field(default_factory=dict)  # what a failed case's row records besides its error

    @property
    def columns(self) -> list[str]:
        """The metric columns of the results store: the study's, then how far the run got."""
        return [*self.metric_names, "sim_time"]


GENERIC = Study()
