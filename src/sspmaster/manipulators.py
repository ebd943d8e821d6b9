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

from .config import load_mapping
from .errors import SspError, did_you_mean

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
        bad_window = not (math.isfinite(self.start) and not math.isnan(self.end))  # an end may be +inf
        if bad_value or bad_window or not self.end > self.start:
            raise SspError(f"override of {self.target}: value {self.value!r} and [{self.start}, {self.end}) invalid")

    def targets(self) -> list[str]:
        return [self.target]

    def check_schedule(self, t0: float, h: float, n_steps: int) -> None:
        """The window must contain a communication point t0 + k h (k < n_steps) at which it applies."""
        k = max(0, math.ceil((self.start - _EPS - t0) / h))
        while k > 0 and t0 + (k - 1) * h >= self.start - _EPS:
            k -= 1
        while t0 + k * h < self.start - _EPS:
            k += 1
        if k <= n_steps - 1 and t0 + k * h < self.end - _EPS:
            return
        end = "the end" if math.isinf(self.end) else f"{self.end:g} s"
        before = max(0, min(k - 1, n_steps - 1))
        raise SspError(
            f"override of {self.target}: the window from {self.start:g} s to {end} contains no communication "
            f"point of the run (t = {t0:g} + k * {h:g} s, k < {n_steps}; the nearest are "
            f"{t0 + before * h:.9g} s and {t0 + min(k, n_steps) * h:.9g} s), so it would never apply"
        )

    def bind(self, view) -> None:
        """Resolve the target (called once, in initialisation)."""
        from .wiring import coerce_to

        self.input = view.input(self.target)
        self.value = coerce_to(self.input.slot.type, self.value, f"override of {self.target}")
        self.base = self.input.get()

    def apply(self, view, t: float) -> None:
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
    _check_keys(data, ("override", "overrides"), "key", str(path))
    entries = data.get("override", data.get("overrides", []))
    if not isinstance(entries, list):
        raise SspError("'override' must be a list of tables", str(path))
    out = []
    for i, e in enumerate(entries):
        if not isinstance(e, dict):
            raise SspError(f"override #{i + 1} is not a table", str(path))
        _check_keys(e, ENTRY_KEYS, f"key of override #{i + 1}", str(path))
        try:
            value = e["value"]
            value = value if isinstance(value, (bool, int, str)) else float(value)
            out.append(
                ScheduledOverride(str(e["target"]), value, float(e.get("start", 0.0)), float(e.get("end", math.inf)))
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise SspError(f"override #{i + 1}: {exc}", str(path)) from None
    return out


ENTRY_KEYS = ("target", "value", "start", "end")


def _check_keys(table: dict, known, what: str, label: str) -> None:
    """Unknown keys are errors, with the closest known key (a typo must not silently do nothing)."""
    for key in table:
        if key not in known:
            raise SspError(f"unknown {what} {key!r}{did_you_mean(key, known) or '; known: ' + ', '.join(known)}", label)
