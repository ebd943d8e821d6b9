"""Manipulators change inputs before they are set: scheduled overrides and scenario files.

A scenario file (JSON or TOML) lists overrides of Real inputs::

    [[override]]
    target = "plant.Fx"      # component.input
    value = 80.0
    start = 10.0             # seconds, inclusive
    end = 10.05              # seconds, exclusive (omit: until the end)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..config import load_mapping
from ..errors import SspError

_EPS = 1e-9


@dataclass
class ScheduledOverride:
    """Hold ``target`` at ``value`` for start <= t < end; outside it the input is left as it is."""

    target: str
    value: float
    start: float = 0.0
    end: float = math.inf

    def __post_init__(self) -> None:
        if "." not in self.target:
            raise SspError(f"override target {self.target!r} must be component.input")
        if not (math.isfinite(self.value) and self.end > self.start):
            raise SspError(f"override of {self.target}: value {self.value!r} and [{self.start}, {self.end}) invalid")

    def targets(self) -> list[str]:
        return [self.target]

    def bind(self, ex) -> None:
        """Resolve the target in the execution's input vector (called once, in initialisation)."""
        self.index = ex.in_index[self.target]
        self.base = float(ex.U[self.index])
        self.fed = not bool(ex.unfed[self.index])

    def apply(self, ex, k: int, t: float) -> None:
        if self.start - _EPS <= t < self.end - _EPS:
            ex.U[self.index] = self.value
        elif not self.fed:
            ex.U[self.index] = self.base


def load_scenario(path: str | Path) -> list[ScheduledOverride]:
    """Read the overrides of a JSON or TOML scenario file."""
    path = Path(path)
    try:
        data = load_mapping(path)
    except (OSError, ValueError) as exc:
        raise SspError(f"cannot read scenario: {exc}", str(path)) from None
    entries = data.get("override", data.get("overrides", []))
    if not isinstance(entries, list):
        raise SspError("'override' must be a list of tables", str(path))
    out = []
    for i, e in enumerate(entries):
        try:
            out.append(ScheduledOverride(str(e["target"]), float(e["value"]), float(e.get("start", 0.0)),
                                         float(e.get("end", math.inf))))  # fmt: skip
        except (KeyError, TypeError, ValueError) as exc:
            raise SspError(f"override #{i + 1}: {exc}", str(path)) from None
    return out
