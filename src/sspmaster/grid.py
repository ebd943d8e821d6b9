"""The communication grid t_k = t0 + k h: the one place a time is turned into its step index."""

from __future__ import annotations


def step_index(t: float, t0: float, h: float) -> int:
    """The index k of the grid point t = t0 + k h (rounded: t carries the sums' rounding)."""
    return round((t - t0) / h)


def step_count(t0: float, t_end: float, h: float) -> int:
    """The number of steps of h from t0 to t_end (rounded; ``execution.experiment_frame`` checks it is whole)."""
    return step_index(t_end, t0, h)
