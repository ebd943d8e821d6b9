"""Physical parameters of the quadrotor (paper Sec. 5; docs/EQUATIONS.md, section 1)."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class QuadrotorParams:
    """Rigid-body parameters of eq. (1).

    m: mass [kg]; d: arm length that turns u2..u4 into torques tau = d*[u2, u3, u4] [m];
    g: gravity [m/s^2]; Ix, Iy, Iz: principal moments of inertia [kg m^2].
    """

    m: float = 2.0
    d: float = 0.1
    g: float = 9.81
    Ix: float = 1.2416
    Iy: float = 1.2416
    Iz: float = 1.2416

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not (isinstance(value, (int, float)) and value > 0 and value < float("inf")):
                raise ValueError(f"QuadrotorParams.{name} must be a positive finite number, got {value!r}")

    @property
    def hover_thrust(self) -> float:
        """u1 = m g keeps the vehicle at rest (z axis points down)."""
        return self.m * self.g

    def as_tuple(self) -> tuple[float, float, float, float, float, float]:
        return (self.m, self.d, self.g, self.Ix, self.Iy, self.Iz)


#: (name, unit, description) of each model parameter, in the order of ``as_tuple``
PARAMETER_INFO = (
    ("m", "kg", "mass"),
    ("d", "m", "arm length: torques are d*[u2, u3, u4]"),
    ("g", "m/s2", "gravity (z axis down)"),
    ("Ix", "kg.m2", "inertia about x"),
    ("Iy", "kg.m2", "inertia about y"),
    ("Iz", "kg.m2", "inertia about z"),
)


class SingularityError(ArithmeticError):
    """The feedback-linearising controller left its domain of validity.

    Raised instead of returning inf/NaN when the thrust state zeta approaches 0, when |phi| or
    |theta| approaches pi/2 (det Delta -> 0, docs/EQUATIONS.md, section 2), or when the state reconstruction of
    Sec. 4.2 would take arcsin of a number outside [-1, 1].  ``quantity`` names what crossed the
    limit and ``value`` is its value.
    """

    def __init__(self, message: str, quantity: str, value: float) -> None:
        super().__init__(message)
        self.quantity = quantity
        self.value = value
