"""Symbolic oracle for the Lie derivatives of the extended quadrotor (paper Sec. 3).

The 14-state extended system (2), with the corrections of docs/EQUATIONS.md, is written as f(x) and
g_i(x) exactly as the paper prints them, and sympy computes the diffeomorphism Phi(x) of eq. (4) and
the decoupling pair b(x), Delta(x) of eq. (6) by repeated Lie differentiation.  The runtime code in
``ftq_fmu.core.linearization`` is a hand derivation in vector form; tests compare the two.
"""

from __future__ import annotations

import sympy as sp

STATE = "X Y Z psi theta phi Vx Vy Vz zeta eta p q r"


def extended_model():
    """Return (x, f, G, h, params) of system (3): dx/dt = f(x) + sum_i g_i(x) ubar_i, y = h(x)."""
    x = sp.symbols(STATE, real=True)
    X, Y, Z, psi, th, ph, Vx, Vy, Vz, zeta, eta, p, q, r = x
    m, d, g, Ix, Iy, Iz = sp.symbols("m d g Ix Iy Iz", positive=True)
    S, C, T = sp.sin, sp.cos, sp.tan
    # R e3, the thrust direction of R = Rz(psi) Ry(theta) Rx(phi) (docs/EQUATIONS.md, section 1)
    re3 = (
        C(psi) * S(th) * C(ph) + S(ph) * S(psi),
        S(psi) * S(th) * C(ph) - C(psi) * S(ph),
        C(ph) * C(th),
    )
    f = sp.Matrix(
        [
            Vx,
            Vy,
            Vz,
            S(ph) / C(th) * q + C(ph) / C(th) * r,  # psi dot  (row 3 of W omega, first row of W)
            C(ph) * q - S(ph) * r,  # theta dot
            p + q * T(th) * S(ph) + r * C(ph) * T(th),  # phi dot
            -re3[0] * zeta / m,
            -re3[1] * zeta / m,
            g - re3[2] * zeta / m,
            eta,
            0,
            (Iy - Iz) / Ix * q * r,
            (Iz - Ix) / Iy * p * r,
            (Ix - Iy) / Iz * p * q,
        ]
    )
    G = sp.zeros(14, 4)
    G[10, 0] = 1
    G[11, 1] = d / Ix
    G[12, 2] = d / Iy
    G[13, 3] = d / Iz
    h = [X, Y, Z, psi]
    return sp.Matrix(x), f, G, h, (m, d, g, Ix, Iy, Iz)


def lie(expr, field, x):
    return sp.expand((sp.Matrix([expr]).jacobian(x) * field)[0])


def derive():
    x, f, G, h, params = extended_model()
    degrees = (4, 4, 4, 2)
    phi_rows, b_rows, delta_rows = [], [], []
    for hi, ri in zip(h, degrees):
        chain = [hi]
        for _ in range(ri - 1):
            chain.append(lie(chain[-1], f, x))
        phi_rows.extend(chain)
        top = chain[-1]
        b_rows.append(lie(top, f, x))
        delta_rows.append([lie(top, G[:, j], x) for j in range(4)])
    return x, params, phi_rows, b_rows, delta_rows


def numeric_oracle():
    """Lambdify Phi, b, Delta: f(x14, m, d, g, Ix, Iy, Iz) -> (phi[14], b[4], delta[4][4])."""
    x, params, phi_rows, b_rows, delta_rows = derive()
    args = (list(x), *params)
    return sp.lambdify(args, (phi_rows, b_rows, delta_rows), modules="math", cse=True)
