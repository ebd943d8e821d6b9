"""Batch co-simulation sweeps: specification, executors (serial, process pool, dask.distributed), store."""

from .spec import Case, SweepSpec, load_spec
from .store import ResultsStore

__all__ = ["Case", "ResultsStore", "SweepSpec", "load_spec"]
