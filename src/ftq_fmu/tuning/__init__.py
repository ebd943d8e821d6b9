"""LMI tuning of the fixed-time differentiator (Theorem 4.1, Proposition 4.1, Algorithm 1)."""

from .tuner import TuneResult, TuningError, tune

__all__ = ["TuneResult", "TuningError", "tune"]
