"""A first-order wind gust: the living example of "Adding a block" (README).

The gust force F (N, inertial frame, z down) follows a step of amplitude A switched on at t_on
through a first-order lag of time constant tau:

    tau dF/dt = A 1(t >= t_on) - F,   F(t) = A (1 - exp(-(t - t_on) / tau)) for t >= t_on.

``step`` advances F by h exactly for a target held over the step (the lag's zero-order-hold
discretisation F <- A + (F - A) exp(-h / tau)), so the block adds no integration error.  It feeds
the plant's disturbance forces Fx, Fy, Fz (Remark 2.1 of the paper).
"""

from __future__ import annotations

from math import exp

from .variables import Table, Variable, family

FORCE_NAMES = ("Fx", "Fy", "Fz")


class WindGust:
    """The gust's state: the force F (3) of a lag toward the step A 1(t >= t_on)."""

    def __init__(self, amplitude, tau: float, t_on: float) -> None:
        if tau <= 0.0:
            raise ValueError(f"the gust's time constant tau must be positive, got {tau}")
        self.amplitude = tuple(float(a) for a in amplitude)
        self.tau, self.t_on = float(tau), float(t_on)
        self.force = [0.0, 0.0, 0.0]

    @classmethod
    def from_parameters(cls, p: dict) -> WindGust:
        return cls([p[n] for n in VARIABLES.group("amplitude")], p["tau"], p["t_on"])

    def step(self, t: float, h: float) -> None:
        """Advance F from t to t + h (the target of the step is the one of t)."""
        decay = exp(-h / self.tau)
        target = self.amplitude if t >= self.t_on else (0.0, 0.0, 0.0)
        self.force = [a + (f - a) * decay for a, f in zip(target, self.force)]


#: the gust block's variables (FMU ``FtqWindGust``): signal ``force`` out
VARIABLES = Table(
    "wind_gust",
    "First-order wind gust on the quadrotor: a force step through a lag (the living example of a new block)",
    (
        *family([f"A_{n}" for n in FORCE_NAMES], "parameter", "amplitude", ("N",) * 3, "gust amplitude {}"),
        Variable("tau", "parameter", 0.5, "s", "time constant of the gust's lag"),
        Variable("t_on", "parameter", 1.0, "s", "when the gust starts"),
        *family(FORCE_NAMES, "output", "force", ("N",) * 3, "gust force {} on the plant"),
    ),
)
