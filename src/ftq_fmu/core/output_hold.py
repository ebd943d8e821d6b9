"""An output-based controller for the convergence phase [0, T_max] (Sec. 4.1's remark after Theorem 4.1).

The paper: "to avoid some unstable behaviour of the closed-loop system during the convergence phase
some output based (e.g. PI controller) can be utilised on the time interval [0, T_max]".  The FL
controller's ``hold_mode = "pd"`` is this option: while it holds (``FLController.hold_end``), the
command comes from ``OutputHold``, which reads only the measured outputs y = [X, Y, Z, psi] (eq. 2),
never the differentiator's estimates, which may still be peaking.

- **Rates**: a first-order dirty derivative of each measured output, D(s) = s / (tau s + 1),
  discretised by Tustin's rule on the sampling grid (``DirtyDerivative``):
  d_k = beta d_{k-1} + c (y_k - y_{k-1}), beta = (2 tau - h) / (2 tau + h), c = 2 / (2 tau + h).
  A ramp of slope a gives d_k = a (1 - beta^k) exactly; it starts at rest (d_0 = 0).
- **The law**: the hierarchical PID of Sec. 5.1 (``pid.PIDController``, its small-angle planner and
  attitude loop reused, not copied) fed with the measured X, Y, Z, psi, the dirty-derivative rates
  in place of Vx, Vy, Vz and r (the yaw rate ~ r near hover), and theta, phi, p, q from an internal
  model.  Gains by the PID's rule (``pid.pole_matched_gains``): X, Y, Z and psi double poles at
  ``linearization.OUTER_LOOP_POLE`` (the FL outer loop's), the roll/pitch loop at 4 x that.
  Small angles: u1 = m (g - a_z), theta_d = -(a_x C psi + a_y S psi) / g,
  phi_d = -(a_x S psi - a_y C psi) / g, clamped at +-20 deg (``PIDGains.max_tilt_deg``).
- **Attitude without measuring it**: theta, phi, p, q are not outputs.  The rotational part of
  eq. (1) does not depend on the position, so the controller integrates it (``plant.rigid_body_rhs``,
  RK4, the commanded torques, no disturbance) from rest and level, as every run of the project
  starts.  Without disturbance torques this model is the plant's attitude to within the coupling's
  one-step lag; under them it drifts, which is why this controller is meant for [0, T_max] only.
- **The differentiator's v**: v = 0 is the exact top derivative only in hover.  While the PD moves
  the vehicle, v is the model's y^(r) = b + Delta ubar (eq. 6) at [measured position, model attitude,
  zeta = u1, eta = du1/dt], ubar = [0, u2, u3, u4].
- **Hand-over** (``FLController``): the FL law's dynamic extension takes the thrust being applied,
  zeta = u1 of the last PD step, and its slope eta = du1/dt (the last difference), so u1 does not jump.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from . import snapshot
from .linearization import lie_derivatives
from .params import QuadrotorParams
from .pid import PIDController, PIDGains
from .plant import rigid_body_rhs, rk4_step

HOLD_MODES = ("open_loop", "pd")
DIRTY_TAU = 0.02  # s: the dirty derivative's time constant, 1/25 of the outer loop's 1/2 s
_NO_DISTURBANCE = (0.0,) * 6
_THETA, _PHI, _P, _Q = 4, 5, 9, 10  # in the plant's STATE_NAMES


@dataclass
class DirtyDerivative:
    """d/dt of sampled signals through s / (tau s + 1), Tustin-discretised (module docstring).

    ``rate(t, y)`` evaluates d at the sample (t, y), the same value however often it is asked at that
    instant; ``commit()`` makes that sample the previous one (once per step, as a controller advances)."""

    tau: float = DIRTY_TAU
    size: int = 4

    def __post_init__(self) -> None:
        if not self.tau > 0.0:
            raise ValueError(f"dirty-derivative tau must be > 0, got {self.tau!r}")
        self.t_prev: float | None = None
        self.y_prev = [0.0] * self.size
        self.d_prev = [0.0] * self.size
        self._pending = (None, list(self.y_prev), list(self.d_prev))

    def rate(self, t: float, y) -> list[float]:
        y = [float(v) for v in y]
        if self.t_prev is None or t <= self.t_prev:  # the first sample: at rest
            d = [0.0] * self.size if self.t_prev is None else list(self.d_prev)
        else:
            h = t - self.t_prev
            beta, c = (2.0 * self.tau - h) / (2.0 * self.tau + h), 2.0 / (2.0 * self.tau + h)
            d = [beta * dp + c * (yk - yp) for dp, yk, yp in zip(self.d_prev, y, self.y_prev)]
        self._pending = (float(t), y, d)
        return d

    def commit(self) -> None:
        t, y, d = self._pending
        if t is not None:
            self.t_prev, self.y_prev, self.d_prev = t, list(y), list(d)

    STATE_FIELDS = ("t_prev", "y_prev", "d_prev")


@dataclass
class OutputHold:
    """The output-based controller of the module docstring: ``compute(t, y, ref)`` -> u (4), then
    ``advance(h)``; ``v`` and ``eta`` are what the FL controller publishes and hands over."""

    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    gains: PIDGains = field(default_factory=PIDGains)
    tau: float = DIRTY_TAU

    def __post_init__(self) -> None:
        self.pid = PIDController(self.params, self.gains)
        self.filter = DirtyDerivative(self.tau)
        self.model = [0.0] * 12  # the attitude model's state (its position entries unused)
        self.u = [self.params.hover_thrust, 0.0, 0.0, 0.0]
        self.u1_prev: float | None = None  # u1 of the last committed step, for eta = du1/dt
        self.eta = 0.0
        self.v = [0.0] * 4
        self.rates = [0.0] * 4

    def compute(self, t: float, y, ref) -> list[float]:
        """u from the measured outputs ``y`` (4) and the reference (18) at time t."""
        X, Y, Z, psi = (float(v) for v in y)
        self.rates = dX, dY, dZ, dpsi = self.filter.rate(t, y)
        m = self.model
        x12 = [X, Y, Z, psi, m[_THETA], m[_PHI], dX, dY, dZ, m[_P], m[_Q], dpsi]
        self.pid.compute(t, x12, ref)
        self.u = [float(v) for v in self.pid.u]
        h = None if self.filter.t_prev is None or t <= self.filter.t_prev else t - self.filter.t_prev
        self.eta = 0.0 if self.u1_prev is None or h is None else (self.u[0] - self.u1_prev) / h
        x14 = [X, Y, Z, psi, m[_THETA], m[_PHI], dX, dY, dZ, self.u[0], self.eta, *m[9:12]]
        _, b, delta = lie_derivatives(x14, self.params)
        ubar = (0.0, *self.u[1:])
        self.v = [bi + sum(dij * uj for dij, uj in zip(row, ubar)) for bi, row in zip(b, delta)]
        return list(self.u)

    def advance(self, h: float) -> None:
        """Commit the sample, integrate the PID's attitude-error integrals and the attitude model over h."""
        self.filter.commit()
        self.pid.advance(h)
        self.model = rk4_step(rigid_body_rhs, self.model, h, 1, self.u, _NO_DISTURBANCE, self.params)
        self.u1_prev = self.u[0]

    def state(self) -> dict:
        """What evolves, as plain data (``snapshot``)."""
        return {
            "filter": snapshot.capture(self.filter, DirtyDerivative.STATE_FIELDS),
            "pid": self.pid.state(),
            **snapshot.capture(self, ("model", "u", "u1_prev", "eta", "v", "rates")),
        }

    def restore(self, state: dict) -> None:
        s = snapshot.checked(state, self.state(), "OutputHold", optional=("u1_prev", "t_prev"))
        self.pid.restore(s["pid"])
        for f in DirtyDerivative.STATE_FIELDS:
            setattr(self.filter, f, s["filter"][f])
        self.filter._pending = (None, [], [])  # the next compute makes the next sample
        for f in ("model", "u", "u1_prev", "eta", "v", "rates"):
            setattr(self, f, s[f])
