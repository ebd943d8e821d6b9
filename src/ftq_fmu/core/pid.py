"""Hierarchical PID baseline of Sec. 5.1 (valid only in the small-angle zone, < 20 degrees).

Outer loop: PD on X, Y (with the reference's acceleration as feed-forward) gives commanded
accelerations a_x, a_y; a small-angle attitude planner turns them into theta_d, phi_d, clamped to
+-20 degrees. Altitude: PD on Z with u1 = m (g - a_z) (z axis down).  Inner loop: PID on the
phi, theta, psi errors with the derivative acting on the body rates p, q, r.

Small-angle model (z down, u1 ~ m g): X'' ~ -g (theta C psi + phi S psi),
Y'' ~ -g (theta S psi - phi C psi).

**Gains by a stated rule** (``pole_matched_gains``), so that the comparison with the FL controller
is fair: every outer loop gets the closed-loop poles of the FL outer loop (all at -2 rad/s,
``controller.FLGains``): X, Y, Z and psi are double integrators under the PD, e'' + kd e' + kp e = 0,
so kp = 4, kd = 4 put both poles at -2.  The roll/pitch loop it commands must be faster than the
outer loop (a cascade): its PID on the double integrator, s^3 + kd s^2 + kp s + ki, gets a triple
pole at -8 rad/s (4 x the outer loop): kd = 24, kp = 192, ki = 512.  Yaw is a PD at -2, -2 like the
FL's psi channel, which has no integral action either (ki_yaw = 0).  (Before, hand-picked gains
put the X, Y poles at -1 and the roll/pitch loop at about -6: the PID lost to FL on X, Y partly
because it was slower by design.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import cos, radians, sin

from . import snapshot
from .linearization import OUTER_LOOP_POLE
from .params import MODEL_PARAMETERS, QuadrotorParams
from .plant import INPUT_NAMES, INPUT_UNITS, STATE_NAMES, STATE_UNITS
from .trajectory import REF, REFERENCE_NAMES, REFERENCE_UNITS
from .variables import Table, Variable, dataclass_parameters, family, parameter_field

OUTER_POLE = -OUTER_LOOP_POLE  # rad/s: the FL outer loop's poles, as a rate (linearization.OUTER_LOOP_POLE)
INNER_POLE = 8.0  # rad/s: the roll/pitch loop, 4 x faster than the outer loops it serves


def pole_matched_gains(outer: float = OUTER_POLE, inner: float = INNER_POLE) -> dict[str, float]:
    """The rule of the module docstring: PD double poles at -outer, a roll/pitch PID triple pole at -inner."""
    pd = {"kp": outer**2, "kd": 2.0 * outer}  # (s + outer)^2
    return {
        "kp_xy": pd["kp"],
        "kd_xy": pd["kd"],
        "kp_z": pd["kp"],
        "kd_z": pd["kd"],
        "kp_att": 3.0 * inner**2,  # (s + inner)^3 = s^3 + 3 inner s^2 + 3 inner^2 s + inner^3
        "ki_att": inner**3,
        "kd_att": 3.0 * inner,
        "kp_yaw": pd["kp"],
        "ki_yaw": 0.0,
        "kd_yaw": pd["kd"],
    }


_RULE = pole_matched_gains()


@dataclass(frozen=True)
class PIDGains:
    """Defaults: ``pole_matched_gains()`` (the module docstring's rule)."""

    kp_xy: float = parameter_field(_RULE["kp_xy"], "1/s2", "X, Y position gain (poles at -2)")
    kd_xy: float = parameter_field(_RULE["kd_xy"], "1/s", "X, Y velocity gain (poles at -2)")
    kp_z: float = parameter_field(_RULE["kp_z"], "1/s2", "Z position gain (poles at -2)")
    kd_z: float = parameter_field(_RULE["kd_z"], "1/s", "Z velocity gain (poles at -2)")
    kp_att: float = parameter_field(_RULE["kp_att"], "1/s2", "roll, pitch proportional gain (poles at -8)")
    ki_att: float = parameter_field(_RULE["ki_att"], "1/s3", "roll, pitch integral gain (poles at -8)")
    kd_att: float = parameter_field(_RULE["kd_att"], "1/s", "roll, pitch rate gain (poles at -8)")
    kp_yaw: float = parameter_field(_RULE["kp_yaw"], "1/s2", "yaw proportional gain (poles at -2)")
    ki_yaw: float = parameter_field(_RULE["ki_yaw"], "1/s3", "yaw integral gain (0: a PD, as the FL psi channel)")
    kd_yaw: float = parameter_field(_RULE["kd_yaw"], "1/s", "yaw rate gain (poles at -2)")
    max_tilt_deg: float = parameter_field(20.0, "deg", "clamp of the commanded roll and pitch")


@dataclass
class PIDController:
    """Same plant-facing interface as ``FLController``: ``compute(t, x12, ref)``, ``advance(h)``."""

    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    gains: PIDGains = field(default_factory=PIDGains)

    def __post_init__(self) -> None:
        self.integral = [0.0, 0.0, 0.0]  # phi, theta, psi error integrals
        self._err = [0.0, 0.0, 0.0]
        self.u = [self.params.hover_thrust, 0.0, 0.0, 0.0]
        self.attitude_cmd = [0.0, 0.0]  # theta_d, phi_d

    @classmethod
    def from_parameters(cls, p: dict) -> PIDController:
        """The PID configured by its block parameters (``VARIABLES``)."""
        return cls(QuadrotorParams.from_parameters(p), PIDGains(**{v.name: p[v.name] for v in _GAINS}))

    def compute(self, t: float, x, ref) -> None:
        p, k = self.params, self.gains
        X, Y, Z, psi, th, ph, vx, vy, vz, pr, qr, rr = x[:12]
        Xd, dXd, d2Xd, _, _ = ref[REF["X"]]
        Yd, dYd, d2Yd, _, _ = ref[REF["Y"]]
        Zd, dZd, d2Zd, _, _ = ref[REF["Z"]]
        psid, dpsid, _ = ref[REF["psi"]]
        ax = d2Xd - k.kd_xy * (vx - dXd) - k.kp_xy * (X - Xd)  # PD with feed-forward
        ay = d2Yd - k.kd_xy * (vy - dYd) - k.kp_xy * (Y - Yd)
        az = d2Zd - k.kd_z * (vz - dZd) - k.kp_z * (Z - Zd)
        sps, cps = sin(psi), cos(psi)
        lim = radians(k.max_tilt_deg)
        th_d = max(-lim, min(lim, -(ax * cps + ay * sps) / p.g))
        ph_d = max(-lim, min(lim, -(ax * sps - ay * cps) / p.g))
        self.attitude_cmd = [th_d, ph_d]
        e = [ph_d - ph, th_d - th, psid - psi]
        self._err = e
        i = self.integral
        s = p.d
        self.u = [
            p.m * (p.g - az),
            p.Ix / s * (k.kp_att * e[0] + k.ki_att * i[0] - k.kd_att * pr),
            p.Iy / s * (k.kp_att * e[1] + k.ki_att * i[1] - k.kd_att * qr),
            p.Iz / s * (k.kp_yaw * e[2] + k.ki_yaw * i[2] - k.kd_yaw * (rr - dpsid)),
        ]

    def advance(self, h: float) -> None:
        """Integrate the attitude error integrals over h (held errors)."""
        self.integral = [self.integral[j] + h * self._err[j] for j in range(3)]

    #: what evolves as the PID computes and advances: the integrals, the held errors, the last outputs
    STATE_FIELDS = ("integral", "_err", "u", "attitude_cmd")

    def state(self) -> dict:
        """What evolves, as plain data (``snapshot``): ``STATE_FIELDS``."""
        return snapshot.capture(self, self.STATE_FIELDS)

    def restore(self, state: dict) -> None:
        """Continue from ``state()``'s data (of a PID with the same parameters); ``ValueError``
        naming the field if it is not such data (nothing is changed then)."""
        s = snapshot.checked(state, self.state(), "PIDController")
        for f in self.STATE_FIELDS:
            setattr(self, f, s[f])


_GAINS = dataclass_parameters(PIDGains, "gains")

#: the PID block's variables (FMU ``FtqPid``): ``x`` and ``ref`` in, ``u`` and ``attitude_cmd`` out
VARIABLES = Table(
    "pid",
    "Hierarchical PID baseline (Sec. 5.1); valid for tilt below 20 degrees",
    (
        *MODEL_PARAMETERS,
        *_GAINS,
        *family(STATE_NAMES, "input", "x", STATE_UNITS, "plant state {}"),
        *family(REFERENCE_NAMES, "input", "ref", REFERENCE_UNITS, "reference {}"),
        *family(INPUT_NAMES, "output", "u", INPUT_UNITS, "command {}"),
        Variable("theta_d", "output", 0.0, "rad", "commanded pitch", "attitude_cmd"),
        Variable("phi_d", "output", 0.0, "rad", "commanded roll", "attitude_cmd"),
    ),
)
