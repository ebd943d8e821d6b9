"""Persistent bounded disturbances on the plant (Remark 2.1, eqs. (9)-(10), Corollary 4.1).

Each of the six outputs d_j, j in (Fx, Fy, Fz, Mp, Mq, Mr) (forces in N in the inertial frame,
z down; moments in N m about the body axes, the plant's disturbance inputs), is

    d_j(t) = 0                                                    for t < t_on,
    d_j(t) = b_j + a_j sin(2 pi f_j (t - t_on) + phi_j)           for t >= t_on,

with the bias b_j, amplitude a_j, frequency f_j (Hz) and phase phi_j (rad) per axis, all zero by
default (no disturbance), and one switch-on time t_on.  ``f_j = 0`` or ``a_j = 0`` gives the
constant disturbance b_j (+ a_j sin phi_j); a small f_j the slowly varying one.

**The bound it implies** (what Corollary 4.1's ISS statement needs: ``c`` there is a bound on the
disturbance):

    sup_t |d_j(t)| <= |b_j| + |a_j|            (``bound``; equal to it when f_j > 0),
    sup_t |d_j^(k)(t)| <= (2 pi f_j)^k |a_j|    for t > t_on, k >= 1 (``derivative_bound``),

the derivatives being what enters the higher rows of the output chains (a force F enters X'' as
F / m, so X^(4) sees F'' / m).

**Discretisation**: exact samples.  ``step(t, h)`` sets the outputs to d(t + h), the formula at the
end of the step, so the value published at every communication point t_k is d(t_k) exactly (no
integration).  The master holds each input over the step (zero-order hold), so the plant sees the
staircase d(t_k) on [t_k, t_k + h): its sup is at most the bound above, and it differs from the
continuous d by at most 2 pi f_j |a_j| h (the sine's slope over one step).
"""

from __future__ import annotations

from math import pi, sin

from . import snapshot
from .plant import DISTURBANCE_NAMES, DISTURBANCE_UNITS
from .variables import Table, Variable, family

GROUPS = ("bias", "amplitude", "frequency", "phase")


class Disturbance:
    """The six disturbance signals (``DISTURBANCE_NAMES``) of the module docstring."""

    def __init__(self, bias, amplitude, frequency, phase, t_on: float = 0.0) -> None:
        n = len(DISTURBANCE_NAMES)
        self.bias, self.amplitude, self.frequency, self.phase = (
            tuple(float(v) for v in vec) for vec in (bias, amplitude, frequency, phase)
        )
        for group, vec in zip(GROUPS, (self.bias, self.amplitude, self.frequency, self.phase)):
            if len(vec) != n:
                raise ValueError(f"disturbance {group} needs {n} entries ({DISTURBANCE_NAMES}), got {len(vec)}")
        if any(f < 0.0 for f in self.frequency):
            raise ValueError(f"disturbance frequencies must be >= 0, got {self.frequency}")
        self.t_on = float(t_on)
        self.value = [0.0] * n

    @classmethod
    def from_parameters(cls, p: dict) -> Disturbance:
        vecs = [[p[n] for n in VARIABLES.group(g)] for g in GROUPS]
        return cls(*vecs, t_on=p["t_on"])

    def at(self, t: float) -> list[float]:
        """d(t) of the module docstring (all six)."""
        if t < self.t_on:
            return [0.0] * len(self.bias)
        s = t - self.t_on
        terms = zip(self.bias, self.amplitude, self.frequency, self.phase)
        return [b + a * sin(2.0 * pi * f * s + ph) for b, a, f, ph in terms]

    def start(self, t0: float) -> None:
        """The outputs at the start time t0."""
        self.value = self.at(t0)

    def step(self, t: float, h: float, t_end: float | None = None) -> None:
        """The outputs at the end of the step from t (``t_end``: that instant on the host's grid)."""
        self.value = self.at(t + h if t_end is None else t_end)

    #: what evolves: the outputs last computed (everything else is the configuration)
    STATE_FIELDS = ("value",)

    def state(self) -> dict:
        """What evolves, as plain data (``snapshot``): ``STATE_FIELDS``."""
        return snapshot.capture(self, self.STATE_FIELDS)

    def restore(self, state: dict) -> None:
        """Continue from ``state()``'s data (of a disturbance with the same parameters); ``ValueError``
        naming the field if it is not such data (nothing is changed then)."""
        s = snapshot.checked(state, self.state(), "Disturbance")
        self.value = s["value"]

    def bound(self) -> tuple[float, ...]:
        """sup_t |d_j(t)| <= |b_j| + |a_j| per axis (the c of Corollary 4.1, axis by axis)."""
        return tuple(abs(b) + abs(a) for b, a in zip(self.bias, self.amplitude))

    def derivative_bound(self, k: int) -> tuple[float, ...]:
        """sup |d_j^(k)| <= (2 pi f_j)^k |a_j| for t > t_on (k >= 1; k = 0 is ``bound``)."""
        if k == 0:
            return self.bound()
        return tuple((2.0 * pi * f) ** k * abs(a) for a, f in zip(self.amplitude, self.frequency))


def _family(group: str, unit_of, text: str) -> tuple:
    """The parameters ``<group>_<axis>`` of one kind, one per axis (``text`` names the axis as ``{}``)."""
    return tuple(
        Variable(f"{group}_{n}", "parameter", 0.0, unit_of(u), text.format(n), group)
        for n, u in zip(DISTURBANCE_NAMES, DISTURBANCE_UNITS)
    )


#: the disturbance block's variables (FMU ``FtqDisturbance``): signal ``dist`` out
VARIABLES = Table(
    "disturbance",
    "Persistent bounded disturbance on the plant: bias + amplitude sin(2 pi f (t - t_on) + phase) per axis "
    "(Remark 2.1, Corollary 4.1)",
    (
        *_family("bias", lambda u: u, "constant part b of disturbance {}"),
        *_family("amplitude", lambda u: u, "sine amplitude a of disturbance {}"),
        *_family("frequency", lambda u: "Hz", "sine frequency f of disturbance {}"),
        *_family("phase", lambda u: "rad", "sine phase of disturbance {} at t_on"),
        Variable("t_on", "parameter", 0.0, "s", "when the disturbance starts (zero before)"),
        *family(DISTURBANCE_NAMES, "output", "dist", DISTURBANCE_UNITS, "disturbance {} on the plant (Remark 2.1)"),
    ),
)
