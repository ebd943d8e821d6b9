"""Dynamic feedback linearisation of the quadrotor (paper Sec. 3 and 4.3).

The 14-state extended vector is ``x = [X Y Z psi theta phi Vx Vy Vz zeta eta p q r]`` (paper order),
with the dynamic extension ``u1 = zeta, dzeta/dt = eta, deta/dt = ubar1`` and ``u2..u4 = ubar2..4``.
"""

from __future__ import annotations

from math import cos, sin

from .channels import CHANNELS, NAMES, flattened
from .params import QuadrotorParams, SingularityError
from .trajectory import REF
from .variables import Index, signal_slice

EXTENDED_STATE_NAMES = (
    "X",
    "Y",
    "Z",
    "psi",
    "theta",
    "phi",
    "Vx",
    "Vy",
    "Vz",
    "zeta",
    "eta",
    "p",
    "q",
    "r",
)
#: Relative degrees of the outputs X, Y, Z, psi (Sec. 3.2.1): 4 + 4 + 4 + 2 = 14, no zero dynamics.
RELATIVE_DEGREES = tuple(c.order for c in CHANNELS)
#: Names of Phi(x), eq. (4): each output and its derivatives up to order r_i - 1.
OUTPUTS = NAMES
PHI_NAMES = flattened("", -1)[0]
#: positions in the extended state (``XI.zeta``, ``XI.theta``, ...)
XI = Index(EXTENDED_STATE_NAMES)
#: where each output's y, y', ..., y^(r-1) sit in Phi (and in the estimates z); with the reference's
#: ``trajectory.REF``, the outer loop, the reconstruction and the PID read their signals by name
PHI = {c.name: signal_slice(PHI_NAMES, c.names("", c.order - 1)) for c in CHANNELS}


def extend_state(x12, zeta: float, eta: float) -> list[float]:
    """Insert the controller's dynamic-extension states into the plant's 12-state vector."""
    return [*x12[:9], zeta, eta, *x12[9:12]]


def rotation(psi: float, theta: float, phi: float) -> tuple[tuple[float, float, float], ...]:
    """R = Rz(psi) Ry(theta) Rx(phi) of Sec. 2 (R12 corrected to C psi S theta S phi - S psi C phi)."""
    sps, cps = sin(psi), cos(psi)
    sth, cth = sin(theta), cos(theta)
    sph, cph = sin(phi), cos(phi)
    return (
        (cps * cth, cps * sth * sph - sps * cph, cps * sth * cph + sph * sps),
        (cth * sps, sps * sth * sph + cps * cph, sps * sth * cph - cps * sph),
        (-sth, cth * sph, cph * cth),
    )


def lie_derivatives(x14, params: QuadrotorParams, R=None):
    """Phi(x) of eq. (4) and b(x), Delta(x) of eq. (6) at the extended state x.

    Returns ``(phi, b, delta)`` as lists: phi (14) = [X, dX, d2X, d3X, Y.., Z.., psi, dpsi];
    b (4) = [L_f^{r_i} h_i]; delta (4 x 4) = [L_{g_j} L_f^{r_i - 1} h_i], so that
    y_i^{(r_i)} = b_i + sum_j delta_ij ubar_j.

    Derived in vector form.  With n = R e3 the thrust axis and omega = [p, q, r], dR/dt = R [omega]x
    gives dn = R (omega x e3) = R [q, -p, 0] and d2n = R (omega x (omega x e3) + domega x e3), so

        d2P = g e3 - zeta n / m,
        d3P = -(eta n + zeta dn) / m,
        d4P = -(ubar1 n + 2 eta dn + zeta d2n) / m,

    with J domega = -omega x J omega + d [ubar2, ubar3, ubar4].  For yaw,
    dpsi = (S phi q + C phi r) / C theta and
    d2psi = [(C phi q - S phi r) dphi + S phi dq + C phi dr] / C theta + dpsi T theta dtheta.
    The symbolic Lie derivatives of the paper's f, g_i (tests/lie_symbolic.py) agree with these.
    ``R``: ``rotation(psi, theta, phi)`` of this state, if the caller has it already.
    """
    m, d, g, ix, iy, iz = params.m, params.d, params.g, params.Ix, params.Iy, params.Iz
    X, Y, Z, psi, th, ph, vx, vy, vz, zeta, eta, p, q, r = x14
    R = R or rotation(psi, th, ph)
    n = (R[0][2], R[1][2], R[2][2])
    R0, R1, R2 = R
    nd = (R0[0] * q - R0[1] * p, R1[0] * q - R1[1] * p, R2[0] * q - R2[1] * p)  # R [q, -p, 0]
    # drift part of domega (no torque input); omega x (omega x e3) = [r p, r q, -(p^2 + q^2)]
    wd = ((iy - iz) * q * r / ix, (iz - ix) * p * r / iy, (ix - iy) * p * q / iz)
    c = (r * p + wd[1], r * q - wd[0], -(p * p + q * q))
    ndd = [Ri[0] * c[0] + Ri[1] * c[1] + Ri[2] * c[2] for Ri in R]
    sph, cph, sth, cth = sin(ph), cos(ph), sin(th), cos(th)
    dpsi = (sph * q + cph * r) / cth
    dth = cph * q - sph * r
    dph = p + (q * sph + r * cph) * sth / cth
    phi_out = [
        X,
        vx,
        -zeta * n[0] / m,
        -(eta * n[0] + zeta * nd[0]) / m,
        Y,
        vy,
        -zeta * n[1] / m,
        -(eta * n[1] + zeta * nd[1]) / m,
        Z,
        vz,
        g - zeta * n[2] / m,
        -(eta * n[2] + zeta * nd[2]) / m,
        psi,
        dpsi,
    ]
    b = [-(2.0 * eta * nd[i] + zeta * ndd[i]) / m for i in range(3)]
    b.append(((cph * q - sph * r) * dph + sph * wd[1] + cph * wd[2]) / cth + dpsi * sth / cth * dth)
    k2, k3 = zeta * d / (m * ix), zeta * d / (m * iy)
    delta = [[-n[i] / m, k2 * R[i][1], -k3 * R[i][0], 0.0] for i in range(3)]
    delta.append([0.0, 0.0, sph * d / (iy * cth), cph * d / (iz * cth)])
    return phi_out, b, delta


def det_delta(x14, params: QuadrotorParams) -> float:
    """Closed form of det Delta (docs/EQUATIONS.md, section 2): -d^3 zeta^2 cos(phi) / (Ix Iy Iz m^3 cos(theta))."""
    m, d, _, ix, iy, iz = params.as_tuple()
    zeta, th, ph = x14[XI.zeta], x14[XI.theta], x14[XI.phi]
    return -(d**3) * zeta**2 * cos(ph) / (ix * iy * iz * m**3 * cos(th))


def check_domain(x14, params: QuadrotorParams, zeta_min: float, cos_min: float) -> None:
    """Raise SingularityError where Delta is (nearly) singular: zeta -> 0, |phi| or |theta| -> pi/2.

    Delta is singular at zeta = 0; a negative zeta (rotors pulling) is outside the model too, so any
    zeta <= zeta_min raises.
    """
    zeta, th, ph = x14[XI.zeta], x14[XI.theta], x14[XI.phi]
    if not zeta > zeta_min:
        raise SingularityError(
            f"thrust state zeta = {zeta:.6g} N is not above {zeta_min:.3g} N: Delta(x) is singular at 0",
            "zeta",
            zeta,
        )
    for name, angle in (("phi", ph), ("theta", th)):
        if not abs(cos(angle)) > cos_min:
            raise SingularityError(f"{name} = {angle:.6g} rad is at the singularity |{name}| = pi/2", name, angle)


def control_law(x14, b, v, params: QuadrotorParams, R=None) -> list[float]:
    """Eq. (7): ubar = alpha(x) + beta(x) v = Delta^{-1}(x) (v - b(x)), inverted in closed form.

    The X, Y, Z rows of Delta are R [-(d zeta/(m Iy)) e1 ubar3 + (d zeta/(m Ix)) e2 ubar2 - e3 ubar1/m]:
    multiplying them by R^T (R is orthonormal) decouples ubar1, ubar2 and ubar3; the psi row then
    gives ubar4.  Call ``check_domain`` first: the divisions are by zeta, cos(phi) and cos(theta).
    ``R``: ``rotation(psi, theta, phi)`` of this state, if the caller has it already.
    """
    m, d, ix, iy, iz = params.m, params.d, params.Ix, params.Iy, params.Iz
    psi, th, ph, zeta = x14[XI.psi], x14[XI.theta], x14[XI.phi], x14[XI.zeta]
    R = R or rotation(psi, th, ph)
    e = [v[i] - b[i] for i in range(4)]
    w = [R[0][j] * e[0] + R[1][j] * e[1] + R[2][j] * e[2] for j in range(3)]  # R^T e_P
    u3 = -m * iy * w[0] / (zeta * d)
    u4 = (e[3] * cos(th) - sin(ph) * d * u3 / iy) * iz / (cos(ph) * d)
    return [-m * w[2], m * ix * w[1] / (zeta * d), u3, u4]


def monic_polynomial(roots) -> list[complex]:
    """Coefficients of prod(s - r), highest power first, as ``numpy.poly``: the product built one
    factor (s - r) at a time, c_i <- c_i - r c_(i-1).  Plain Python (the controller FMU carries no numpy)."""
    c = [complex(1.0)]
    for r in roots:
        c = [c[0], *(c[i] - r * c[i - 1] for i in range(1, len(c))), -r * c[-1]]
    return c


#: rad/s: where the outer loop's closed-loop poles are placed, all of them (Sec. 4.3); the FL
#: controller's default gains K1..K6 and the PID baseline's outer loops (``pid.pole_matched_gains``)
#: are both derived from it
OUTER_LOOP_POLE = -2.0


def outer_loop_gains_from_poles(poles4=(OUTER_LOOP_POLE,) * 4, poles2=(OUTER_LOOP_POLE,) * 2) -> tuple[float, ...]:
    """K1..K6 of the outer loop (Sec. 4.3) from the desired closed-loop poles.

    s^4 + K4 s^3 + K3 s^2 + K2 s + K1 = prod(s - p) for the X, Y, Z channels and
    s^2 + K6 s + K5 = prod(s - p) for psi.  All poles at -2 give (16, 32, 24, 8, 4, 4).
    """
    if len(poles4) != 4 or len(poles2) != 2:
        raise ValueError("pole placement needs 4 poles for X, Y, Z and 2 for psi")
    poles4, poles2 = [complex(p) for p in poles4], [complex(p) for p in poles2]
    if any(p.real >= 0 for p in poles4 + poles2):
        raise ValueError(f"poles must be in the open left half plane, got {poles4}, {poles2}")
    c4 = [c.real for c in monic_polynomial(poles4)]
    c2 = [c.real for c in monic_polynomial(poles2)]
    return tuple(float(c) for c in (c4[4], c4[3], c4[2], c4[1], c2[2], c2[1]))


def outer_loop(phi, ref, gains) -> list[float]:
    """Virtual input v of Sec. 4.3 (derivative orders as restored in docs/EQUATIONS.md, section 2).

    ``phi`` holds (estimated) outputs and derivatives in the order of eq. (4); ``ref`` holds
    [X_d..d4X_d, Y_d.., Z_d.., psi_d, dpsi_d, d2psi_d] (18 values).  With e = y - y_d:
    v_i = d4y_d - K4 d3e - K3 d2e - K2 de - K1 e (X, Y, Z) and v_4 = d2psi_d - K6 de - K5 e.
    """
    k1, k2, k3, k4, k5, k6 = gains
    v = []
    for ch in ("X", "Y", "Z"):
        y, dy, d2y, d3y = phi[PHI[ch]]
        yd, dyd, d2yd, d3yd, d4yd = ref[REF[ch]]
        v.append(d4yd - k4 * (d3y - d3yd) - k3 * (d2y - d2yd) - k2 * (dy - dyd) - k1 * (y - yd))
    psi, dpsi = phi[PHI["psi"]]
    psid, dpsid, d2psid = ref[REF["psi"]]
    v.append(d2psid - k6 * (dpsi - dpsid) - k5 * (psi - psid))
    return v
