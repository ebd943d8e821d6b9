"""State reconstruction of Sec. 4.2, with the corrected formulas of docs/EQUATIONS.md, section 3.

From the differentiators' estimates of the outputs' derivatives and the controller's own
dynamic-extension states zeta, eta, recover the attitude theta, phi and the body rates p, q, r that
the outputs do not measure.  With exact output derivatives these are identities of the model.
"""

from __future__ import annotations

from math import asin, cos, sin

from .linearization import PHI
from .params import QuadrotorParams, SingularityError

RECONSTRUCTED_NAMES = ("theta", "phi", "p", "q", "r")
RECONSTRUCTED_UNITS = ("rad", "rad", "rad/s", "rad/s", "rad/s")


def _asin_checked(value: float, name: str) -> float:
    if not abs(value) < 1.0:
        raise SingularityError(f"state reconstruction: sin({name}) = {value:.6g} is outside (-1, 1)", name, value)
    return asin(value)


def reconstruct(z, zeta: float, eta: float, params: QuadrotorParams) -> tuple[float, ...]:
    """Return (theta, phi, p, q, r) from z = Phi(x) (14 values, order of eq. (4)), zeta and eta.

    phi   = arcsin(-m (X'' S psi - Y'' C psi) / zeta)
    theta = arcsin(-m (X'' C psi + Y'' S psi) / (zeta C phi))
    phi'  = (-m X''' S psi + m Y''' C psi + psi' zeta C phi S theta - eta S phi) / (zeta C phi)
    theta'= -(m X'''(S phi S theta S psi + C psi C phi) + m Y'''(C phi S psi - S phi C psi S theta)
              + psi' zeta C phi S phi C theta^2 + eta S theta) / (C theta C phi^2 zeta)
    p = phi' - S theta psi',  q = C phi theta' + S phi C theta psi',  r = -S phi theta' + C phi C theta psi'
    """
    m = params.m
    _, _, xdd, x3 = z[PHI["X"]]
    _, _, ydd, y3 = z[PHI["Y"]]
    psi, dpsi = z[PHI["psi"]]
    if zeta == 0.0:
        raise SingularityError("state reconstruction: zeta = 0", "zeta", zeta)
    sps, cps = sin(psi), cos(psi)
    ph = _asin_checked(-m * (xdd * sps - ydd * cps) / zeta, "phi")
    sph, cph = sin(ph), cos(ph)
    th = _asin_checked(-m * (xdd * cps + ydd * sps) / (zeta * cph), "theta")
    sth, cth = sin(th), cos(th)
    dph = (-m * x3 * sps + m * y3 * cps + dpsi * zeta * cph * sth - eta * sph) / (zeta * cph)
    dth = -(
        m * x3 * (sph * sth * sps + cps * cph)
        + m * y3 * (cph * sps - sph * cps * sth)
        + dpsi * zeta * cph * sph * cth**2
        + eta * sth
    ) / (cth * cph**2 * zeta)
    p = dph - sth * dpsi
    q = cph * dth + sph * cth * dpsi
    r = -sph * dth + cph * cth * dpsi
    return th, ph, p, q, r
