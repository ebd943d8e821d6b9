"""The output channels of the flat outputs (Sec. 3.2.1): the one table every block reads them from.

The controlled outputs of the quadrotor are X, Y, Z and psi.  Each has a relative degree r (4 for
the positions, 2 for the yaw; eq. (5)): the reference carries it to y_d^(r), Phi(x) and the
differentiator's estimates to y^(r-1), and the differentiator runs one chain of m = r integrators
on it with the gains of its **gain group** (``L`` for m = 4, ``L_psi`` for m = 2; Theorem 4.1).
``rate`` names the plant's state that holds the channel's first derivative where there is one
(the body rates p, q, r are not psi').

Every name derived from a channel (``X_d``, ``dX_d``, ... ``d4X_d``; ``X_hat`` ... ``d3X_hat``; the
units ``m``, ``m/s``, ... ``m/s4``) comes from here, so a channel is declared once.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Channel:
    """One flat output: its name, relative degree, unit, differentiator gain group, rate state."""

    name: str
    order: int  # relative degree r (eq. 5)
    unit: str
    gains: str  # the differentiator's gain group for its chain of m = r integrators
    rate: str | None = None  # the plant state equal to the channel's first derivative

    def names(self, suffix: str, order: int) -> list[str]:
        """``[Xs, dXs, d2Xs, ...]`` up to the derivative ``order`` (``suffix`` "_d", "_hat", "")."""
        return derivative_names(f"{self.name}{suffix}", order)

    def units(self, order: int) -> list[str]:
        """The units of the channel and its derivatives up to ``order``: m, m/s, m/s2, ..."""
        return [derivative_unit(self.unit, k) for k in range(order + 1)]


#: the four flat outputs, in the order of every vector that holds them
CHANNELS = (
    Channel("X", 4, "m", "L", "Vx"),
    Channel("Y", 4, "m", "L", "Vy"),
    Channel("Z", 4, "m", "L", "Vz"),
    Channel("psi", 2, "rad", "L_psi"),
)
NAMES = tuple(c.name for c in CHANNELS)
BY_NAME = {c.name: c for c in CHANNELS}
#: the differentiator's gain group of a chain of m integrators: {4: "L", 2: "L_psi"}
GAIN_GROUPS = {c.order: c.gains for c in CHANNELS}


def derivative_names(base: str, order: int) -> list[str]:
    """``[base, dbase, d2base, ...]`` up to the given derivative order."""
    return [base] + [f"d{base}" if k == 1 else f"d{k}{base}" for k in range(1, order + 1)]


def derivative_unit(unit: str, k: int) -> str:
    """The unit of the k-th time derivative of a quantity in ``unit``: m, m/s, m/s2, ..."""
    return unit if k == 0 else f"{unit}/s" if k == 1 else f"{unit}/s{k}"


def flattened(suffix: str, order_offset: int) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(names, units) of every channel and its derivatives up to ``r + order_offset``, channel after
    channel: the layout of the reference (offset 0), the estimates and Phi(x) (offset -1)."""
    names, units = [], []
    for c in CHANNELS:
        names += c.names(suffix, c.order + order_offset)
        units += c.units(c.order + order_offset)
    return tuple(names), tuple(units)
