"""Manipulators change inputs before they are set: scheduled overrides and scenario files.

A manipulator sees the execution through its ``View``: ``view.input(name)`` gives a handle on one
input (``get``, ``set``, ``fed``).  A scenario file (JSON or TOML) lists overrides of inputs of
components (``component.input``) or of the system (a system input connector's name)::

    [[override]]
    target = "plant.Fx"      # component.input, or a system input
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
    value: float | int | bool | str
    start: float = 0.0
    end: float = math.inf

    def __post_init__(self) -> None:
        bad_value = isinstance(self.value, float) and not math.isfinite(self.value)
        if bad_value or not self.end > self.start:
            raise SspError(f"override of {self.target}: value {self.value!r} and [{self.start}, {self.end}) invalid")

    def targets(self) -> list[str]:
        return [self.target]

    def bind(self, view) -> None:
        """Resolve the target (called once, in initialisation)."""
        from .execution import coerce_to

        self.input = view.input(self.target)
        self.value = coerce_to(self.input.slot.type, self.value, f"override of {self.target}")
        self.base = self.input.get()

    def apply(self, view, k: int, t: float) -> None:
        if self.start - _EPS <= t < self.end - _EPS:
            self.input.set(self.value)
        elif not self.input.fed:
            self.input.set(self.base)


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
            value = e["value"]
            value = value if isinstance(value, (bool, int, str)) else float(value)
            out.append(
                ScheduledOverride(str(e["target"]), value, float(e.get("start", 0.0)), float(e.get("end", math.inf)))
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise SspError(f"override #{i + 1}: {exc}", str(path)) from None
    return out
