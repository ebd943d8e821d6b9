"""Physical parameters of the quadrotor (paper Sec. 5; docs/EQUATIONS.md, section 1)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .variables import dataclass_parameters, parameter_field


@dataclass(frozen=True)
class QuadrotorParams:
    """Rigid-body parameters of eq. (1).

    m: mass [kg]; d: arm length that turns u2..u4 into torques tau = d*[u2, u3, u4] [m];
    g: gravity [m/s^2]; Ix, Iy, Iz: principal moments of inertia [kg m^2].
    """

    m: float = parameter_field(2.0, "kg", "mass")
    d: float = parameter_field(0.1, "m", "arm length: torques are d*[u2, u3, u4]")
    g: float = parameter_field(9.81, "m/s2", "gravity (z axis down)")
    Ix: float = parameter_field(1.2416, "kg.m2", "inertia about x")
    Iy: float = parameter_field(1.2416, "kg.m2", "inertia about y")
    Iz: float = parameter_field(1.2416, "kg.m2", "inertia about z")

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

    @classmethod
    def from_parameters(cls, p: dict) -> QuadrotorParams:
        """The parameters named as in ``MODEL_PARAMETERS`` out of a block's parameter values."""
        return cls(**{v.name: p[v.name] for v in MODEL_PARAMETERS})


#: the rigid-body parameters as block variables (the plant, the FL controller and the PID declare them)
MODEL_PARAMETERS = dataclass_parameters(QuadrotorParams, "model")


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
