"""LMI tuner of the fixed-time differentiator: certified gains L and T_max (Sec. 4.1, Algorithm 1).

``tune(m, mu, alpha)`` solves the corrected conditions (``lmi.py``, DERIVATION.md) once at the
reference scale alpha0 = 1 and maps the result to any alpha by the problem's scaling invariance
(alpha -> alpha / s with L_j -> L_j / s^j, settling time -> s times the settling time):

1. grid N lambda-points (log-spaced on (0, lambda_hi]) x N/2 gamma-points (on [0, 1]) per piece;
2. solve: alternate (A) P fixed -> LMI in L and the S-multipliers tau, and (B) L, tau fixed -> LMI
   in P, first maximising the margin t in  M + tau N <= -t P,  then minimising the weighted gain
   sum_j L_j / w^j subject to t >= t_req (large gains amplify noise);
3. check: the exact slice margin (1-D minimisation over tau per point) on a grid 10x denser in
   each direction, up to lambda_max = sqrt((P^-1)_11), plus the lambda -> 0 limits;
4. if the check fails, N <- N + 10 and repeat (Algorithm 1).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from math import comb
from pathlib import Path

import numpy as np

from .lmi import PIECES, Chain, lambda_max, limit_margins, slice_margins


class TuningError(RuntimeError):
    """No certified gain was found (or the arguments are invalid)."""


@dataclass
class TuneResult:
    m: int
    mu: float
    alpha: float
    T_max: float
    L: list[float]
    P: list[list[float]]
    feasible: bool
    solver: str
    time_s: float
    margin: float
    solve_grid: list[int]
    check_grid: list[int]
    iterations: list[dict] = field(default_factory=list)
    lambda_max: float = 0.0

    def to_json(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(asdict(self), indent=2) + "\n")
        return path

    @classmethod
    def from_json(cls, path: str | Path) -> TuneResult:
        return cls(**json.loads(Path(path).read_text()))


def _grid(n: int, lam_hi: float, lam_lo: float = 1e-6):
    """n lambda points: log-spaced on [lam_lo, 0.9 lam_hi] and four near the tip lam_hi of the
    ellipsoid, where the slices shrink to a point; n // 2 gamma points on [0, 1]."""
    tip = lam_hi * np.array([0.95, 0.99, 0.999, 1.0])
    lams = np.concatenate([np.geomspace(lam_lo, 0.9 * lam_hi, max(2, n - len(tip))), tip])
    gams = np.linspace(0.0, 1.0, max(2, n // 2))
    return lams, gams


def _sym(M):
    return (M + M.T) / 2


class _Solver:
    """The two convex sub-problems of the alternating solve (cvxpy)."""

    def __init__(self, chain: Chain, alpha: float, lams, gams, lam_hi: float, solver: str):
        self.chain, self.alpha, self.solver, self.lam_hi = chain, alpha, solver, lam_hi
        self.points = [(p, lam, gam) for p in PIECES for lam in lams for gam in gams]
        self.K = {pt: chain.K(pt[0], pt[1], pt[2]) for pt in self.points}

    def _constraints(self, P, L, taus, t, norm, cp):
        ch, a = self.chain, self.alpha
        cons = []
        for j, pt in enumerate(self.points):
            piece, lam, _ = pt
            H = ch.H(piece)
            if isinstance(L, np.ndarray):
                F = ch.A - np.outer(self.K[pt] * L, ch.C[0])
            else:
                F = ch.A - cp.reshape(cp.multiply(self.K[pt], L), (ch.m, 1), order="F") @ ch.C
            M = P @ F + F.T @ P + a * (H @ P + P @ H) + taus[j] * (ch.CC - lam * lam * P)
            cons.append(_sym(M) << -t * norm)
        if isinstance(P, np.ndarray):  # the lambda -> 0 limits do not involve L
            return cons
        E = np.eye(ch.m)[:, 1:]
        for piece in PIECES:
            H = ch.H(piece)
            cons.append(_sym(E.T @ (P @ ch.A + ch.A.T @ P + a * (H @ P + P @ H)) @ E) << -t * (E.T @ norm @ E))
        return cons

    def step_gain(self, P, t_req=None, weights=None, t_cap: float = 10.0):
        """(A) P fixed: maximise t up to t_cap (or, with t_req, minimise the weighted gain at margin t_req)."""
        import cvxpy as cp

        m = self.chain.m
        L, taus = cp.Variable(m), cp.Variable(len(self.points))
        t = cp.Variable() if t_req is None else t_req
        cons = self._constraints(P, L, taus, t, P, cp) + [L >= 0]
        if t_req is None:
            prob = cp.Problem(cp.Maximize(t), cons + [t <= t_cap])
        else:
            prob = cp.Problem(cp.Minimize(weights @ L), cons)
        try:
            prob.solve(solver=self.solver)
        except cp.error.SolverError:
            return None, None, -np.inf, "solver_error"
        if L.value is None:
            return None, None, -np.inf, prob.status
        return np.array(L.value), np.array(taus.value), float(t.value if t_req is None else t_req), prob.status

    def step_lyapunov(self, L, taus, P_prev):
        """(B) L and tau fixed: an LMI in P, maximising t (normalised by the previous P)."""
        import cvxpy as cp

        ch = self.chain
        P, t = cp.Variable((ch.m, ch.m), symmetric=True), cp.Variable()
        cons = self._constraints(P, L, taus, t, P_prev, cp)
        cons += [P >> ch.CC / self.lam_hi**2, cp.trace(P) == float(np.trace(P_prev)), t <= 10.0]
        cons += [_sym(ch.H(p) @ P + P @ ch.H(p)) >> 1e-6 * P_prev for p in PIECES]
        prob = cp.Problem(cp.Maximize(t), cons)
        try:
            prob.solve(solver=self.solver)
        except cp.error.SolverError:
            return None, -np.inf, "solver_error"
        if P.value is None:
            return None, -np.inf, prob.status
        return _sym(np.array(P.value)), float(t.value), prob.status


def initial_guess(chain: Chain, omega: float):
    """Pole placement at -omega and the Lyapunov matrix of the scaled chain (weights omega^-(j-1))."""
    from scipy.linalg import solve_continuous_lyapunov

    m = chain.m
    L = np.array([comb(m, i) * omega**i for i in range(1, m + 1)])
    F = chain.A - np.outer(L, chain.C[0])
    S = np.diag(omega ** -np.arange(m, dtype=float))
    P = solve_continuous_lyapunov(F.T, -S @ S)
    return L, _sym(P / P[0, 0])


def dense_check(chain: Chain, P, L, alpha, n_lam: int, n_gam: int, lam_lo: float = 1e-8) -> float:
    """The smallest exact slice margin on an n_lam x n_gam grid per piece, and the lambda -> 0 limits."""
    lam_hi = lambda_max(P)
    lams = np.geomspace(lam_lo, lam_hi, n_lam)
    gams = np.linspace(0.0, 1.0, n_gam)
    LL, GG = np.meshgrid(lams, gams, indexing="ij")
    worst = min(limit_margins(chain, P, alpha))
    for piece in PIECES:
        worst = min(worst, float(np.min(slice_margins(chain, P, L, alpha, piece, LL, GG))))
    return worst


def tune(
    m: int = 4,
    mu: float = 0.02,
    alpha: float | None = 40.0,
    t_max: float | None = None,
    n_start: int = 10,
    n_max: int = 40,
    t_req: float = 0.05,
    solver: str = "CLARABEL",
    omega0: float = 2.0,
    progress=None,
) -> TuneResult:
    """Certified gains for the m-chain differentiator with settling time T_max = 2 / (alpha nu)."""
    if (alpha is None) == (t_max is None):
        raise TuningError("give exactly one of alpha and t_max")
    chain = Chain(int(m), float(mu))
    if alpha is None:
        if not t_max > 0:
            raise TuningError(f"t_max must be > 0, got {t_max}")
        alpha = chain.alpha_for(t_max)
    if not (alpha > 0 and np.isfinite(alpha)):
        raise TuningError(f"alpha must be a positive number, got {alpha}")
    import cvxpy as cp

    if solver not in cp.installed_solvers():
        raise TuningError(f"solver {solver} is not installed; installed: {cp.installed_solvers()}")
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    alpha0 = 1.0
    iterations: list[dict] = []
    n = n_start
    while n <= n_max:
        L, P = initial_guess(chain, omega=omega0 * alpha0)
        t = -np.inf

        def solver_for(P, n=n):  # the grid follows the tip lambda_max(P), which step B cannot push outwards
            lam_hi = lambda_max(P)
            return _Solver(chain, alpha0, *_grid(n, lam_hi), lam_hi, solver)

        for it in range(12):  # phase 1: reach a margin
            sol = solver_for(P)
            L_new, taus, t_a, st = sol.step_gain(P, t_cap=4 * t_req)  # a cap keeps the gains moderate
            if L_new is None:
                break
            L = L_new
            P_new, t, st = sol.step_lyapunov(L, taus, P)
            if P_new is None:
                t = t_a
                break
            P = P_new
            say(f"m={m} N={n} phase 1 iteration {it + 1}: margin {t:.4f}")
            if t >= 2 * t_req:
                break
        candidates = [(L, P)]
        if t >= t_req:  # phase 2: smaller gains at the required margin
            w = 1.0 / np.maximum(L, 1e-12)  # relative to the phase-1 gains
            for it in range(4):
                sol = solver_for(P)
                L_new, taus, _, st = sol.step_gain(P, t_req=t_req, weights=w)
                if L_new is None or st != "optimal" or np.min(L_new) <= 1e-6 * np.max(L_new):
                    break
                P_new, t_b, st = sol.step_lyapunov(L_new, taus, P)
                if P_new is None or st != "optimal" or t_b < t_req:
                    break
                L, P = L_new, P_new
                candidates.append((L, P))
                say(f"m={m} N={n} phase 2 iteration {it + 1}: gains {np.round(L, 3).tolist()}")
        grid_check = (10 * n, 10 * max(2, n // 2))
        for L, P in reversed(candidates):  # the smallest gains that pass the dense check
            margin = dense_check(chain, P, L, alpha0, *grid_check)
            if margin > 0:
                break
        iterations.append({"N": n, "solve_margin": float(t), "check_margin": margin,
                           "time_s": round(time.perf_counter() - t0, 3)})  # fmt: skip
        say(f"m={m} N={n}: dense check on {grid_check[0]}x{grid_check[1]} x2: margin {margin:.4g}")
        if margin > 0:
            break
        n += 10
    else:
        raise TuningError(f"no certified gain for m={m}, mu={mu}: dense check failed up to N={n_max} "
                          f"({iterations})")  # fmt: skip
    # scale from alpha0 to alpha: L_j -> L_j (alpha/alpha0)^j, P -> S P S with S = diag((alpha0/alpha)^(j-1))
    s = alpha / alpha0
    j = np.arange(1, m + 1)
    L_out = L * s**j
    S = np.diag(s ** -(j - 1.0))
    P_out = S @ P @ S
    return TuneResult(
        m=m, mu=mu, alpha=float(alpha), T_max=chain.settling_bound(alpha), L=L_out.tolist(), P=P_out.tolist(),
        feasible=True, solver=solver, time_s=round(time.perf_counter() - t0, 3), margin=float(margin * s),
        solve_grid=[n, max(2, n // 2)], check_grid=[10 * n, 10 * max(2, n // 2)], iterations=iterations,
        lambda_max=lambda_max(P_out),
    )  # fmt: skip


def ssv_parameters(results: list[TuneResult]) -> dict:
    """The differentiator FMU's parameters for tuned channels (m = 4 -> L[..], m = 2 -> L_psi[..])."""
    out: dict = {}
    for r in results:
        key = {4: "L", 2: "L_psi"}.get(r.m)
        if key is None:
            raise TuningError(f"the differentiator FMU has channels with m = 4 and m = 2, not {r.m}")
        out.update({f"{key}[{i}]": float(v) for i, v in enumerate(r.L, 1)})
    mus = {r.mu for r in results}
    if len(mus) != 1:
        raise TuningError(f"all channels share one mu in the FMU; got {sorted(mus)}")
    out["mu"] = results[0].mu
    out["alpha"] = min(r.alpha for r in results)
    return out
