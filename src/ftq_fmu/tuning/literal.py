"""Theorem 4.1 (14)-(16) with Proposition 4.1 (18)-(22), transcribed with the typos fixed.

Fixes: ``P A1 + A1 P`` -> ``P A + A^T P``; Y is a row (1 x m) so C^T Y + Y^T C is m x m, and the
column gain of the error equation (13) is L_e = P^-1 Y^T, i.e. L = -P^-1 Y^T in the observer
convention of (12).  delta (16) and beta (20) enter bilinearly, so they are fixed on a grid.

A necessary condition bounds delta (it does not prove infeasibility): the (1, 1) entry of the
first block of (14) reads 2 Y_1 + alpha P_11 (1 + 2 (H_i)_11) < 0 with (H_i)_11 = 1, so
Y_1 < -3 alpha P_11 / 2; (15) gives alpha >= Y P^-1 Y^T >= Y_1^2 / P_11; together
P_11 < 4 / (9 alpha), and (16) P >= delta C^T C then needs delta < 4 / (9 alpha) (0.0111 for
alpha = 40): the check (17) must then hold on lambda in (0, delta^-1/2] with
delta^-1/2 > (9 alpha / 4)^1/2 = 9.49.  What shows the printed set empty is the scan:
``literal_feasibility`` asks the solvers on a grid of (delta, beta).
"""

from __future__ import annotations

import numpy as np

from .lmi import Chain


def _D(chain: Chain, s: float) -> np.ndarray:
    return np.diag(np.asarray(s, dtype=float) ** chain.rt)


def xi_bar(chain: Chain, i: int, lam: float, gam: float) -> np.ndarray:
    """Xi_i(lam, gam) = lam/2 {D(gam^(i-1) / lam) + D(lam / gam^(i-2)) - 2 I} (Sec. 4.1)."""
    a = gam ** (i - 1) / lam if i == 2 else 1.0 / lam
    b = lam * gam if i == 1 else lam
    return 0.5 * lam * (_D(chain, a) + _D(chain, b) - 2.0 * np.eye(chain.m))


def literal_problem(chain: Chain, alpha: float, delta: float, beta: float, n1: int = 5, n2: int = 5):
    """The cvxpy problem of (14)-(16), (18)-(22) for fixed delta and beta."""
    import cvxpy as cp

    m = chain.m
    A, C = chain.A, chain.C
    I = np.eye(m)
    Hr = np.diag(chain.rt)
    P = cp.Variable((m, m), symmetric=True)
    Y = cp.Variable((1, m))
    eps = 1e-7
    cons = [P >> eps * I, P >> delta * chain.CC, cp.bmat([[alpha * np.eye(1), Y], [Y.T, P]]) >> 0]
    lams = np.linspace(0.0, delta**-0.5, n1 + 1)
    gams = np.linspace(0.0, 1.0, n2 + 1)
    for i in (1, 2):
        H = chain.H(0 if i == 1 else 1)
        Z = cp.Variable((m, m), symmetric=True)
        S, R, M, U = (cp.Variable((m, m), symmetric=True) for _ in range(4))
        first = P @ A + A.T @ P + C.T @ Y + Y.T @ C + alpha * (P + P @ H + H @ P)
        cons += [cp.bmat([[first, P], [P, -Z]]) << 0, P @ H + H @ P >> eps * I]
        cons += [X >> eps * I for X in (Z, S, R, M, U)] + [S @ Hr + Hr @ S >> eps * I]
        cons.append(
            cp.bmat(
                [
                    [2 * Z - Z @ Hr - Hr @ Z, 2 * Z + Z @ Hr - Hr @ Z, 2 * Z - Hr @ Z],
                    [2 * Z - Z @ Hr + Hr @ Z, 2 * Z + Z @ Hr + Hr @ Z + S, 2 * Z + Hr @ Z],
                    [2 * Z - Z @ Hr, 2 * Z + Z @ Hr, 2 * Z + R],
                ]
            )
            >> 0
        )  # (19)
        cons.append(
            cp.bmat([[Z @ Hr + Hr @ Z - beta * Z, Hr @ Z - beta * Z], [Z @ Hr - beta * Z, M - beta * Z]]) >> 0
        )  # (20)
        sgn = (-1) ** i
        cons.append(
            cp.bmat([[2 * M + sgn * (Hr @ M + M @ Hr), 2 * M + sgn * Hr @ M], [2 * M + sgn * M @ Hr, U]]) >> 0
        )  # (21)
        for j in range(1, n1 + 1):
            lj, dl = lams[j], lams[j] - lams[j - 1]
            for s_ in range(1, n2 + 1):
                gs = gams[s_]
                Xs, X0 = xi_bar(chain, i, lj, gs), xi_bar(chain, i, lj, 0.0)
                Dl = _D(chain, lj / gs ** (i - 2)) if gs > 0 or i == 2 else _D(chain, 0.0)
                w = (gs**beta - gams[s_ - 1] ** beta) / (beta * gs**beta)
                lhs = Xs @ Z @ Xs + dl * R + dl / 4 * Dl @ S @ Dl + w * (X0 @ M @ X0 + dl * U)
                cons.append((lhs + lhs.T) / 2 << P)  # (22)
    return cp.Problem(cp.Minimize(0), cons), P, Y


def literal_feasibility(
    m: int = 4,
    mu: float = 0.02,
    alpha: float = 40.0,
    deltas=(1e-3, 1e-2, 0.1, 0.5),
    betas=(0.1, 1.0),
    solvers=("CLARABEL", "SCS"),
) -> list[dict]:
    """Solver status of the literal conditions on a grid of (delta, beta), for each solver."""
    import cvxpy as cp

    chain = Chain(m, mu)
    out = []
    for solver in solvers:
        if solver not in cp.installed_solvers():
            continue
        for delta in deltas:
            for beta in betas:
                prob, P, Y = literal_problem(chain, alpha, delta, beta)
                try:
                    prob.solve(solver=solver)
                    status = prob.status
                except cp.error.SolverError as exc:
                    status = f"solver error: {exc}"
                out.append({"solver": solver, "delta": delta, "beta": beta, "status": status})
    return out
