"""Reference trajectories with derivatives up to order 4 (Sec. 5).

Each scalar trajectory maps t to ``(s, s', s'', s''', s'''')``.  A ``Reference`` combines four of them
into the 18 values the outer loop of Sec. 4.3 needs:
``[X_d..X_d^(4), Y_d..Y_d^(4), Z_d..Z_d^(4), psi_d, psi_d', psi_d'']``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import cos, pi, sin

from .channels import CHANNELS, NAMES, flattened
from .variables import Table, Variable, family, signal_slice

#: the paper's smoothstep lasts 30 s (Sec. 5); circles and figure-eights default to a 20 s period
PAPER_DURATION = 30.0
DEFAULT_PERIOD = 20.0


#: the reference carries each channel (``channels.CHANNELS``) to its relative degree r
REFERENCE_NAMES, REFERENCE_UNITS = flattened("_d", 0)
#: where each channel's y_d, y_d', ..., y_d^(r) sit in the reference vector
REF = {c.name: signal_slice(REFERENCE_NAMES, c.names("_d", c.order)) for c in CHANNELS}

# s(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9 (docs/EQUATIONS.md, section 5)
_SMOOTHSTEP = (0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0)


def _derivative_tables(coeffs, order: int = 4) -> tuple[tuple[float, ...], ...]:
    """Coefficients (highest power first) of a polynomial and its first ``order`` derivatives."""
    tables, c = [], list(coeffs)
    for _ in range(order + 1):
        tables.append(tuple(reversed(c)))
        c = [k * c[k] for k in range(1, len(c))] or [0.0]
    return tuple(tables)


_SMOOTHSTEP_TABLES = _derivative_tables(_SMOOTHSTEP)


def _horner(tables, tau: float) -> list[float]:
    out = []
    for table in tables:
        acc = 0.0
        for a in table:
            acc = acc * tau + a
        out.append(acc)
    return out


@dataclass(frozen=True)
class Constant:
    """Hover / set point: s(t) = value, all derivatives zero."""

    value: float = 0.0

    def __call__(self, t: float) -> tuple[float, ...]:
        return (self.value, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Smoothstep:
    """The paper's reference: from ``start`` to ``end`` in ``duration`` seconds starting at ``t0``.

    9th-order smoothstep, C^4 (derivatives 1..4 vanish at both ends), held constant outside.
    """

    start: float = 0.0
    end: float = 1.0
    duration: float = PAPER_DURATION
    t0: float = 0.0

    def __call__(self, t: float) -> tuple[float, ...]:
        tau = (t - self.t0) / self.duration
        if tau <= 0.0:
            return (self.start, 0.0, 0.0, 0.0, 0.0)
        if tau >= 1.0:
            return (self.end, 0.0, 0.0, 0.0, 0.0)
        amp = self.end - self.start
        v0, v1, v2, v3, v4 = _horner(_SMOOTHSTEP_TABLES, tau)
        inv = 1.0 / self.duration
        return (self.start + amp * v0, amp * v1 * inv, amp * v2 * inv**2, amp * v3 * inv**3, amp * v4 * inv**4)


@dataclass(frozen=True)
class Sinusoid:
    """s(t) = offset + amplitude * sin(2 pi t / period + phase): C-infinity.

    Two sinusoids a quarter period apart make a circle; periods T and T/2 a figure-eight.
    """

    amplitude: float = 1.0
    period: float = 20.0
    phase: float = 0.0
    offset: float = 0.0

    def __call__(self, t: float) -> tuple[float, ...]:
        w = 2.0 * pi / self.period
        a = w * t + self.phase
        s, c = sin(a), cos(a)
        amp = self.amplitude
        return (
            self.offset + amp * s,
            amp * w * c,
            -amp * w**2 * s,
            -amp * w**3 * c,
            amp * w**4 * s,
        )


@dataclass(frozen=True)
class Reference:
    """Four scalar trajectories for X, Y, Z and psi."""

    x: object = field(default_factory=Smoothstep)
    y: object = field(default_factory=Smoothstep)
    z: object = field(default_factory=Smoothstep)
    psi: object = field(default_factory=Smoothstep)

    def __call__(self, t: float) -> list[float]:
        sx = self.x(t)
        sy = sx if self.y is self.x else self.y(t)
        sz = sx if self.z is self.x else self.z(t)
        spsi = sx if self.psi is self.x else self.psi(t)
        return [*sx, *sy, *sz, *spsi[:3]]


def paper_reference() -> Reference:
    """Sec. 5: the same smoothstep 0 -> 1 in 30 s on X, Y, Z and psi (evaluated once per call)."""
    s = Smoothstep()
    return Reference(s, s, s, s)


def hover_reference(x: float = 0.0, y: float = 0.0, z: float = 0.0, psi: float = 0.0) -> Reference:
    return Reference(Constant(x), Constant(y), Constant(z), Constant(psi))


def circle_reference(radius: float = 1.0, period: float = DEFAULT_PERIOD, altitude: float = 0.0) -> Reference:
    """Horizontal circle through the origin's neighbourhood: X = R cos, Y = R sin, Z, psi constant."""
    return Reference(
        Sinusoid(radius, period, phase=pi / 2),
        Sinusoid(radius, period),
        Constant(altitude),
        Constant(0.0),
    )


def figure_eight_reference(size: float = 1.0, period: float = DEFAULT_PERIOD) -> Reference:
    """Lemniscate of Gerono: X = a sin(w t), Y = (a/2) sin(2 w t)."""
    return Reference(Sinusoid(size, period), Sinusoid(size / 2, period / 2), Constant(0.0), Constant(0.0))


TRAJECTORIES = {
    "smoothstep": paper_reference,
    "hover": hover_reference,
    "circle": circle_reference,
    "figure_eight": figure_eight_reference,
}


def make_reference(
    kind: str = "smoothstep",
    start=(0.0, 0.0, 0.0, 0.0),
    end=(1.0, 1.0, 1.0, 1.0),
    duration: float = PAPER_DURATION,
    t_begin: float = 0.0,
    radius: float = 1.0,
    period: float = DEFAULT_PERIOD,
) -> Reference:
    """Build a reference from flat parameters (as the Reference FMU and the SSP carry them).

    smoothstep: each channel from ``start[i]`` to ``end[i]`` in ``duration`` s from ``t_begin``;
    hover: held at ``end``; circle / figure_eight: ``radius`` and ``period``, at Z = end[2],
    psi = end[3].
    """
    if kind == "smoothstep":
        if duration <= 0:
            raise ValueError(f"smoothstep duration must be > 0, got {duration!r}")
        chans = [Smoothstep(a, b, duration, t_begin) for a, b in zip(start, end)]
        if len(set(chans)) == 1:  # the paper's case: one trajectory, evaluated once
            chans = [chans[0]] * 4
        return Reference(*chans)
    if kind == "hover":
        return hover_reference(*end)
    if kind in ("circle", "figure_eight"):
        if period <= 0:
            raise ValueError(f"{kind} period must be > 0, got {period!r}")
        base = circle_reference(radius, period) if kind == "circle" else figure_eight_reference(radius, period)
        return Reference(base.x, base.y, Constant(end[2]), Constant(end[3]))
    raise ValueError(f"unknown trajectory {kind!r}; choose one of {sorted(TRAJECTORIES)}")


def reference_from_parameters(p: dict) -> Reference:
    """The reference configured by its block parameters (``VARIABLES``)."""
    return make_reference(
        p["trajectory"],
        [p[n] for n in VARIABLES.group("start")],
        [p[n] for n in VARIABLES.group("end")],
        p["duration"],
        p["t_begin"],
        p["radius"],
        p["period"],
    )


_CHANNEL_UNITS = tuple(c.unit for c in CHANNELS)
_CHANNELS = NAMES

#: the reference block's variables (FMU ``FtqReference``): signal ``ref`` out
VARIABLES = Table(
    "reference",
    "Reference trajectory: smoothstep (paper Sec. 5), hover, circle or figure_eight",
    (
        Variable("trajectory", "parameter", "smoothstep", "", f"one of {', '.join(TRAJECTORIES)}"),
        *family(
            [f"{c}_start" for c in _CHANNELS], "parameter", "start", _CHANNEL_UNITS, "smoothstep start value of {}"
        ),
        *family(
            [f"{c}_end" for c in _CHANNELS], "parameter", "end", _CHANNEL_UNITS, "smoothstep end / set point {}", 1.0
        ),
        Variable("duration", "parameter", PAPER_DURATION, "s", "smoothstep duration"),
        Variable("t_begin", "parameter", 0.0, "s", "smoothstep start time"),
        Variable("radius", "parameter", 1.0, "m", "circle radius / figure-eight size"),
        Variable("period", "parameter", DEFAULT_PERIOD, "s", "circle / figure-eight period"),
        *family(REFERENCE_NAMES, "output", "ref", REFERENCE_UNITS, "reference {}"),
    ),
)
