"""Feedback-linearising controller with state reconstruction (Secs. 3, 4.2, 4.3).

The controller owns the dynamic-extension states zeta (= u1) and eta.  It is a sampled-data block:
``compute`` evaluates the control law from its inputs at t_k; ``advance`` integrates zeta, eta
exactly over the step with the held ubar1 (zeta+ = zeta + h eta + h^2/2 ubar1, eta+ = eta + h ubar1).

Two modes of measurement:
- ``"true"``: the input is the plant's 12-state vector; the outer loop uses Phi(x) (eq. (4)).
- ``"estimated"``: the input is the differentiator's 14 estimates z; theta, phi, p, q, r come from
  the state reconstruction of Sec. 4.2.

Until ``hold_until`` (typically T_max) the controller may hold a safe hover mode (Sec. 4.1 suggests a
safe mode while the differentiator converges): ubar = 0, so u = [zeta, 0, 0, 0] with zeta = m g,
and v = 0, which is the exact top derivative of every output in hover.  The reconstructed
outputs read 0 while holding.  That is ``hold_mode = "open_loop"`` (the default).  With
``hold_mode = "pd"`` the hold is the output-based controller Sec. 4.1 suggests for [0, T_max]
(``output_hold.OutputHold``): a PD on the measured X, Y, Z, psi (the inputs ``y``, eq. 2; rates
from a dirty derivative of time constant ``hold_tau``) through the PID's small-angle planner, on the
same inputs u1..u4.  It keeps zeta = u1 and eta = du1/dt of the thrust it applies, so when the hold
ends the FL law continues from the dynamic-extension state of that thrust: u1 does not jump.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from . import snapshot
from .differentiator import (
    ESTIMATE_NAMES,
    ESTIMATE_UNITS,
    VIRTUAL_INPUT_NAMES,
    VIRTUAL_INPUT_UNITS,
)
from .linearization import (
    EXTENDED_STATE_NAMES,
    OUTER_LOOP_POLE,
    PHI,
    XI,
    check_domain,
    control_law,
    extend_state,
    lie_derivatives,
    outer_loop,
    outer_loop_gains_from_poles,
    rotation,
)
from .output_hold import DIRTY_TAU, HOLD_MODES, OutputHold
from .params import MODEL_PARAMETERS, QuadrotorParams
from .plant import INPUT_NAMES, INPUT_UNITS, MEASURED_NAMES, MEASURED_UNITS, STATE_NAMES, STATE_UNITS
from .reconstruction import RECONSTRUCTED_NAMES, RECONSTRUCTED_UNITS, reconstruct
from .trajectory import REFERENCE_NAMES, REFERENCE_UNITS
from .variables import Table, Variable, family, vector_parameter

#: the hold's end is a computed bound (T_max = 2 (1 + (m - 1) mu) / (alpha mu)), which lands a few
#: ulps beside the instant it names (3.4000000000000004 for 3.4): instants closer than this are one,
#: so the hold ends at that instant.  (Host time is snapped to its grid by the FMU adapter.)
SAME_INSTANT = 1e-9

MODES = ("true", "estimated")
#: where theta, phi, p, q, r sit in the extended state
_RECONSTRUCTED = tuple(EXTENDED_STATE_NAMES.index(n) for n in RECONSTRUCTED_NAMES)


@dataclass(frozen=True)
class FLGains:
    """Outer-loop gains K1..K6 (Sec. 4.3); ``from_poles`` builds them by pole placement."""

    K: tuple[float, ...] = tuple(float(k) for k in outer_loop_gains_from_poles())  # all at OUTER_LOOP_POLE

    @classmethod
    def from_poles(cls, poles4=(OUTER_LOOP_POLE,) * 4, poles2=(OUTER_LOOP_POLE,) * 2) -> FLGains:
        return cls(tuple(float(k) for k in outer_loop_gains_from_poles(poles4, poles2)))


@dataclass
class FLController:
    """The observer-based controller of Fig. 3, without the observer."""

    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    gains: FLGains = field(default_factory=FLGains)
    mode: str = "estimated"
    hold_until: float = 0.0
    zeta0: float | None = None
    eta0: float = 0.0
    zeta_min: float = 1e-3
    cos_min: float = 1e-3
    #: hold hover also until ``t_max``, the differentiator's certified settling bound (eq. 14), which
    #: the controller receives from it (the FMU's ``T_max`` input): a retune moves the hold with it
    hold_for_convergence: bool = False
    t_max: float = 0.0
    #: what holds until ``hold_end``: "open_loop" (hover, ubar = 0) or "pd" (``output_hold``, Sec. 4.1)
    hold_mode: str = "open_loop"
    hold_tau: float = DIRTY_TAU
    #: the measured outputs [X, Y, Z, psi] (eq. 2) the "pd" hold reads (the FMU's ``y`` inputs)
    y_meas: list = field(default_factory=lambda: [0.0] * 4)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"controller mode must be one of {MODES}, got {self.mode!r}")
        if self.hold_mode not in HOLD_MODES:
            raise ValueError(f"controller hold_mode must be one of {HOLD_MODES}, got {self.hold_mode!r}")
        self.output_hold = OutputHold(self.params, tau=self.hold_tau) if self.hold_mode == "pd" else None
        self.zeta = self.params.hover_thrust if self.zeta0 is None else float(self.zeta0)
        self.eta = float(self.eta0)
        self.ubar = [0.0] * 4
        self.u = [self.zeta, 0.0, 0.0, 0.0]
        self.v = [0.0] * 4
        self.recon = [0.0] * 5
        self.holding = False

    @classmethod
    def from_parameters(cls, p: dict) -> FLController:
        """The controller configured by its block parameters (``VARIABLES``); zeta0 = 0 means m g."""
        return cls(
            QuadrotorParams.from_parameters(p),
            FLGains(tuple(p["K"])),
            p["mode"],
            p["hold_until"],
            p["zeta0"] if p["zeta0"] != 0.0 else None,
            p["eta0"],
            p["zeta_min"],
            hold_for_convergence=p["hold_for_convergence"],
            hold_mode=p["hold_mode"],
            hold_tau=p["hold_tau"],
        )

    @property
    def hold_end(self) -> float:
        """When the hover hold ends: ``hold_until``, or later ``t_max`` with ``hold_for_convergence``."""
        return max(self.hold_until, self.t_max) if self.hold_for_convergence else self.hold_until

    def compute(self, t: float, meas, ref) -> None:
        """Evaluate eq. (7) with the outer loop of Sec. 4.3 at time t.

        ``meas``: plant state (12) in "true" mode, differentiator estimates (14) in "estimated" mode;
        ``ref``: the 18 reference values of ``trajectory.REFERENCE_NAMES``.
        Raises ``SingularityError`` outside the domain where Delta is invertible.
        """
        p = self.params
        self.holding = t < self.hold_end - SAME_INSTANT
        if self.holding and self.output_hold is not None:  # Sec. 4.1: an output-based law on y
            self._output_hold(t, ref)
            return
        if self.holding:  # the estimates may still be peaking: no reconstruction, no law
            self.ubar = [0.0] * 4
            self.v = [0.0] * 4
            self.recon = [0.0] * 5
        else:
            if self.mode == "true":  # the plant's state: Phi(x) from eq. (4)
                x14 = extend_state(meas, self.zeta, self.eta)
                recon = tuple(x14[i] for i in _RECONSTRUCTED)
            else:  # the estimates z of Phi(x): theta, phi, p, q, r from Sec. 4.2
                recon = reconstruct(meas, self.zeta, self.eta, p)
                th, ph, pr, qr, rr = recon
                X, dX, _, _ = meas[PHI["X"]]
                Y, dY, _, _ = meas[PHI["Y"]]
                Z, dZ, _, _ = meas[PHI["Z"]]
                psi, _ = meas[PHI["psi"]]
                x14 = [X, Y, Z, psi, th, ph, dX, dY, dZ, self.zeta, self.eta, pr, qr, rr]  # EXTENDED_STATE_NAMES
            self.recon = list(recon)
            check_domain(x14, p, self.zeta_min, self.cos_min)
            R = rotation(x14[XI.psi], x14[XI.theta], x14[XI.phi])
            phi, b, _ = lie_derivatives(x14, p, R)
            v = outer_loop(phi if self.mode == "true" else meas, ref, self.gains.K)
            self.ubar = control_law(x14, b, v, p, R)
            self.v = v
        self.u = [self.zeta, float(self.ubar[1]), float(self.ubar[2]), float(self.ubar[3])]

    def _output_hold(self, t: float, ref) -> None:
        """The "pd" hold: u from ``output_hold``; zeta, eta follow the thrust it applies (the hand-over)."""
        hold = self.output_hold
        self.u = hold.compute(t, self.y_meas, ref)
        self.zeta, self.eta = self.u[0], hold.eta
        self.ubar = [0.0, *self.u[1:]]
        self.v = list(hold.v)
        self.recon = [0.0] * 5

    def advance(self, h: float) -> None:
        """Integrate the dynamic extension zeta' = eta, eta' = ubar1 exactly over h (in the "pd" hold:
        advance the output-based law; zeta stays the thrust it applied)."""
        if self.holding and self.output_hold is not None:
            self.output_hold.advance(h)
            return
        ub1 = float(self.ubar[0])
        self.zeta += h * self.eta + 0.5 * h * h * ub1
        self.eta += h * ub1
        self.u[0] = self.zeta  # u1 = zeta: the thrust for the next step is the state at its start

    #: what evolves as the controller computes and advances: the dynamic extension, the last law's
    #: values, the hold, and the settling bound it last received (``t_max``, an input of the FMU)
    STATE_FIELDS = ("zeta", "eta", "ubar", "u", "v", "recon", "holding", "t_max")

    def state(self) -> dict:
        """What evolves, as plain data (``snapshot``): ``STATE_FIELDS`` (and the "pd" hold's state)."""
        out = snapshot.capture(self, self.STATE_FIELDS)
        if self.output_hold is not None:
            out["output_hold"] = self.output_hold.state()
        return out

    def restore(self, state: dict) -> None:
        """Continue from ``state()``'s data (of a controller with the same parameters);
        ``ValueError`` naming the field if it is not such data (nothing is changed then)."""
        s = snapshot.checked(state, self.state(), "FLController", optional=("u1_prev", "t_prev"))
        if self.output_hold is not None:
            self.output_hold.restore(s["output_hold"])
        for f in self.STATE_FIELDS:
            setattr(self, f, s[f])


#: the FL controller block's variables (FMU ``FtqController``): ``z`` (estimated mode) or ``x`` (true
#: mode) and ``ref`` in; ``u``, ``v``, ``recon``, ``extension`` and ``holding`` out
VARIABLES = Table(
    "controller",
    "Feedback-linearising quadrotor controller (eq. 7, Secs. 4.2-4.3) with dynamic extension zeta, eta",
    (
        *MODEL_PARAMETERS,
        vector_parameter("K", FLGains().K, "outer-loop gain K{i} (Sec. 4.3)"),
        Variable("mode", "parameter", "estimated", "", "estimated: use X_hat..; true: use the plant state X..r"),
        Variable("hold_until", "parameter", 0.0, "s", "hover hold (ubar = 0, v = 0) while time < hold_until"),
        Variable(
            "hold_for_convergence",
            "parameter",
            False,
            "",
            "also hold hover while time < the T_max input (the differentiator's certified settling bound)",
        ),
        Variable(
            "hold_mode",
            "parameter",
            "open_loop",
            "",
            "what holds until the hold ends: open_loop (hover, ubar = 0) or pd (a PD on the measured "
            "outputs X_meas..psi_meas, Sec. 4.1)",
        ),
        Variable("hold_tau", "parameter", DIRTY_TAU, "s", "time constant of the pd hold's dirty derivative"),
        Variable("zeta0", "parameter", 0.0, "N", "initial thrust state zeta; 0 means hover thrust m g"),
        Variable("eta0", "parameter", 0.0, "N/s", "initial eta = d zeta / dt"),
        Variable("zeta_min", "parameter", 1e-3, "N", "singularity guard: zeta <= zeta_min stops the run"),
        *family(ESTIMATE_NAMES, "input", "z", ESTIMATE_UNITS, "estimate {} (estimated mode)"),
        *family(REFERENCE_NAMES, "input", "ref", REFERENCE_UNITS, "reference {}"),
        *family(STATE_NAMES, "input", "x", STATE_UNITS, "plant state {} (true mode only)"),
        Variable("T_max", "input", 0.0, "s", "the differentiator's T_max (eq. 14), connected from it", "t_max"),
        *family(MEASURED_NAMES, "input", "y", MEASURED_UNITS, "measured output {} (eq. 2; hold_mode pd only)"),
        *family(INPUT_NAMES, "output", "u", INPUT_UNITS, "command {}"),
        *family(VIRTUAL_INPUT_NAMES, "output", "v", VIRTUAL_INPUT_UNITS, "virtual input {}"),
        *family([f"{n}_hat" for n in RECONSTRUCTED_NAMES], "output", "recon", RECONSTRUCTED_UNITS, "reconstructed {}"),
        Variable("zeta", "output", 0.0, "N", "dynamic extension zeta (= u1)", "extension"),
        Variable("eta", "output", 0.0, "N/s", "dynamic extension eta", "extension"),
        Variable("holding", "output", 0.0, "", "1 while the hover hold is active", "holding"),
    ),
)
