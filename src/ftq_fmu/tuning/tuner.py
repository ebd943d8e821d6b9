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

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from math import comb

import numpy as np

from ..errors import FtqError
from .lmi import PIECES, Chain, lambda_max, limit_margins, limit_matrix, scale, slice_margins, slice_matrices
from .noise import simulated_top_estimate_noise, top_estimate_noise
from .sdp import LmiProblem


class TuningError(FtqError):
    """No certified gain was found (or the arguments are invalid)."""


def require_solver() -> None:
    """The LMI solver (Clarabel) is an extra of the package: without it, a ``TuningError`` that says
    how to install it, before any work."""
    try:
        import clarabel  # noqa: F401
    except ImportError:
        raise TuningError(
            'the LMI tuner needs its solver, Clarabel, which is not installed: pip install "ftq-fmu[tune]"'
        ) from None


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
    solve_points: int = 0
    omega: float = 0.0  # the pole-placement member: L_j = binom(m, j) omega^j
    noise_amplitude: float = 1e-3
    h: float = 1e-3
    noise_figure: float = 0.0  # linearised RMS of the top estimate (noise.top_estimate_noise)
    noise_rms: float = 0.0  # the same, measured on the nonlinear differentiator


def gamma_points(chain: Chain, n: int) -> np.ndarray:
    """n values of gamma in [0, 1], uniform in s = gamma^nu (the injection sees gamma only through
    gamma^rt_i = s^i), so gamma = 0 and every decade of gamma down to far below 1e-24 are covered:
    s = 0.35 is already gamma = 1e-24 for mu = 0.02."""
    return np.linspace(0.0, 1.0, max(2, n)) ** (1.0 / chain.nu)


def check_gammas(chain: Chain, n: int, gamma_lo: float = 1e-24) -> np.ndarray:
    """The check's gamma points: n uniform in gamma^nu, n log-spaced on [gamma_lo, 1], and 0."""
    return np.unique(np.concatenate([[0.0], gamma_points(chain, n), np.geomspace(gamma_lo, 1.0, max(2, n // 2))]))


def _grid(chain: Chain, n: int, lam_lo: float = 1e-6) -> list[tuple[int, float, float]]:
    """The starting solve grid, (piece, lambda / lambda_max, gamma): n lambdas, log-spaced on
    [lam_lo, 0.9] and four near the tip of the ellipsoid, where the slices shrink to a point, times
    n gammas uniform in gamma^nu, for both pieces."""
    lams = np.concatenate([np.geomspace(lam_lo, 0.9, max(2, n - 4)), [0.95, 0.99, 0.999, 1.0]])
    return [(p, float(lam), float(g)) for p in PIECES for lam in lams for g in gamma_points(chain, n)]


# Clarabel's gap and feasibility tolerances for the search's solves (its default is 1e-8): every
# candidate is certified by the exact slice margins of ``dense_check``, never by a solver's answer,
# so the search needs no more; at 1e-7 each solve takes ~2 fewer of its ~21 iterations
SOLVE_TOL = 1e-7


def _sym(M):
    return (M + M.T) / 2


class _Solver:
    """The two convex sub-problems of the alternating solve, as LMIs for Clarabel (sdp.py).

    On each point (piece, lambda, gamma) of the grid, with M and N of ``lmi.slice_matrices``,
    M + tau N <= -t P_ref must hold, and on the lambda -> 0 limits ``lmi.limit_matrix`` <= -t P_ref.
    For fixed (P, L) that is an LMI in (tau, t) (step A); for fixed (L, tau) an LMI in (P, t) (step B).
    """

    def __init__(self, chain: Chain, alpha: float, points, lam_hi: float):
        """``points``: (piece, lambda / lam_hi, gamma) triples; the lambdas follow the tip lam_hi."""
        self.chain, self.alpha, self.lam_hi = chain, alpha, lam_hi
        self.points = [(p, rel * lam_hi, gam) for p, rel, gam in points]
        self._pieces, self._lam, self._gam = (np.array(column) for column in zip(*self.points))

    def _per_point(self, fn) -> np.ndarray:
        """fn(piece, lam, gam) (the points on axis -3) evaluated for each piece at once, in the points' order."""
        out = None
        for piece in PIECES:
            at = np.flatnonzero(self._pieces == piece)
            if len(at):
                val = fn(piece, self._lam[at], self._gam[at])
                if out is None:
                    out = np.empty(val.shape[:-3] + (len(self.points),) + val.shape[-2:])
                out[..., at, :, :] = val
        return out

    def step_multipliers(self, P, L, t_cap: float):
        """(A) P and L fixed: the multipliers tau and the margin t (maximised up to t_cap).
        Variables x = [tau (points), t]; returns (tau, t) or (None, -inf)."""
        n = len(self.points)
        ch, alpha = self.chain, self.alpha
        M, N = self._per_point(lambda piece, lam, gam: np.stack(slice_matrices(ch, P, L, alpha, piece, lam, gam)))
        prob = LmiProblem(n + 1)
        at = np.stack([np.arange(n), np.full(n, n)], axis=1)  # each point's block is in tau_j and t only
        prob.nsd(M, np.stack([N, np.broadcast_to(P, N.shape)], axis=1), at)
        last = np.eye(n + 1)[-1]
        prob.le(last, t_cap)
        x, _ = prob.solve(-last, tol=SOLVE_TOL)
        if x is None:
            return None, -np.inf
        return x[:n], float(x[-1])

    def step_lyapunov(self, L, taus, P_prev):
        """(B) L and tau fixed: an LMI in P, maximising t (normalised by the previous P).
        Variables x = [P's upper triangle, t]; returns (P, t) or (None, -inf)."""
        ch, m = self.chain, self.chain.m
        iu, ju = np.triu_indices(m)
        basis = np.zeros((len(iu), m, m))
        basis[np.arange(len(iu)), iu, ju] = 1.0
        basis[np.arange(len(iu)), ju, iu] = 1.0
        nv = len(iu) + 1
        prob = LmiProblem(nv)
        zero = np.zeros((m, m))

        def affine(fn, ref):  # fn is affine in P: F0 = fn(0), F_k = fn(E_k) - fn(0); ref multiplies t
            f0 = fn(zero)
            return f0, np.concatenate([np.array([fn(E) - f0 for E in basis]), ref[None]])

        # the slice LMIs M + tau N, affine in P, for every point and basis matrix at once (broadcast)
        tau = np.asarray(taus)[:, None, None]

        def slices(piece, lam, gam):  # (1 + basis, M or N, points, m, m): at P = 0, then at each basis matrix
            M0, N0 = slice_matrices(ch, zero, L, self.alpha, piece, lam, gam)
            M, N = slice_matrices(ch, basis[:, None], L, self.alpha, piece, lam, gam)
            return np.stack([np.concatenate([M0[None], M]), np.concatenate([N0[None], N])], axis=1)

        MN = self._per_point(slices)
        f0 = MN[0, 0] + tau * MN[0, 1]  # (points, m, m)
        Fk = MN[1:, 0] + tau * MN[1:, 1] - f0  # (basis, points, m, m)
        prob.nsd(f0, np.concatenate([np.moveaxis(Fk, 0, 1), np.broadcast_to(P_prev, (len(f0), 1, m, m))], axis=1))
        E = np.eye(m)[:, 1:]
        for piece in PIECES:
            prob.nsd(*affine(lambda P, piece=piece: limit_matrix(ch, P, self.alpha, piece), E.T @ P_prev @ E))
            H = ch.H(piece)
            prob.nsd(*affine(lambda P, H=H: 1e-6 * P_prev - (H @ P + P @ H), zero))
        prob.nsd(*affine(lambda P: ch.CC / self.lam_hi**2 - P, zero))
        prob.eq(np.append([np.trace(Ek) for Ek in basis], 0.0), float(np.trace(P_prev)))
        prob.le(np.eye(nv)[-1], 10.0)
        x, _ = prob.solve(-np.eye(nv)[-1], tol=SOLVE_TOL)
        if x is None:
            return None, -np.inf
        P = np.zeros((m, m))
        P[iu, ju] = x[:-1]
        P[ju, iu] = x[:-1]
        return P, float(x[-1])


def initial_guess(chain: Chain, omega: float):
    """Pole placement at -omega and the Lyapunov matrix of the scaled chain (weights omega^-(j-1)).  The
    Lyapunov solve is ill-conditioned at large omega; the guess only seeds the LMIs, which certify."""
    import warnings

    from scipy.linalg import LinAlgWarning, solve_continuous_lyapunov

    m = chain.m
    L = np.array([comb(m, i) * omega**i for i in range(1, m + 1)])
    F = chain.A - np.outer(L, chain.C[0])
    S = np.diag(omega ** -np.arange(m, dtype=float))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LinAlgWarning)
        P = solve_continuous_lyapunov(F.T, -S @ S)
    return L, _sym(P / P[0, 0])


def dense_check(
    chain: Chain,
    P,
    L,
    alpha,
    n_lam: int,
    n_gam: int,
    lam_lo: float = 1e-24,
    worst: int = 0,
    below: float = 0.0,
    zoom: int = 4,
):
    """The smallest exact slice margin per piece on n_lam lambdas (log-spaced from lam_lo lambda_max to
    lambda_max) x ``check_gammas`` (uniform in gamma^nu, log-spaced down to 1e-24, and 0), and the
    lambda -> 0 limits.  Around the ``zoom`` worst grid points of each piece the minimum is refined
    on a local grid between their neighbours (twice), so the margin does not depend on where the grid
    happens to fall.  With ``worst = k`` it also returns the k worst points of each piece whose
    margin is at most ``below``, as (piece, lambda / lambda_max, gamma) triples (the exchange step)."""
    lam_hi = lambda_max(P)
    lams = np.geomspace(lam_lo * lam_hi, lam_hi, n_lam)
    gams = check_gammas(chain, n_gam)
    LL, GG = np.meshgrid(lams, gams, indexing="ij")
    low = min(limit_margins(chain, P, alpha))

    def piece_check(piece):  # numpy's loops drop the interpreter's lock: the two pieces run at once
        mg = slice_margins(chain, P, L, alpha, piece, LL, GG)
        bad = [
            (piece, float(LL.flat[i] / lam_hi), float(GG.flat[i]))
            for i in np.argsort(mg, axis=None)[:worst]
            if mg.flat[i] <= below
        ]
        return min(float(mg.min()), _zoom(chain, P, L, alpha, piece, lams, gams, mg, zoom)), bad

    with ThreadPoolExecutor(len(PIECES)) as pool:
        checked = list(pool.map(piece_check, PIECES))
    low = min(low, *(m for m, _ in checked))
    points = [pt for _, bad in checked for pt in bad]
    return (low, points) if worst else low


def _zoom(chain: Chain, P, L, alpha, piece, lams, gams, mg, count: int, n: int = 9, depth: int = 2) -> float:
    """The smallest margin on local n x n grids (log lambda, gamma^nu) spanning the neighbours of the
    ``count`` worst points of the grid ``lams x gams``, zooming ``depth`` times on the local minimum."""
    low = np.inf
    for flat in np.argsort(mg, axis=None)[:count]:
        i, j = np.unravel_index(flat, mg.shape)
        lo_l, hi_l = lams[max(i - 1, 0)], lams[min(i + 1, len(lams) - 1)]
        lo_s, hi_s = gams[max(j - 1, 0)] ** chain.nu, gams[min(j + 1, len(gams) - 1)] ** chain.nu
        for _ in range(depth):
            ll, ss = np.geomspace(lo_l, hi_l, n), np.linspace(lo_s, hi_s, n)
            LL, SS = np.meshgrid(ll, ss, indexing="ij")
            local = slice_margins(chain, P, L, alpha, piece, LL, SS ** (1.0 / chain.nu))
            low = min(low, float(local.min()))
            a, b = np.unravel_index(np.argmin(local), local.shape)
            lo_l, hi_l = ll[max(a - 1, 0)], ll[min(a + 1, n - 1)]
            lo_s, hi_s = ss[max(b - 1, 0)], ss[min(b + 1, n - 1)]
    return low


ALPHA0 = 1.0  # the reference scale of the search: gains for another alpha are scaled from it (lmi.scale)


class _Search:
    """The search of ``tune`` at the reference scale ``ALPHA0``: the solve grid grows by the exchange
    step (``passes``), each pole-placement member is certified by alternating the two LMIs
    (``certify``), and ``run`` walks the omega grid down to the floor in rounds."""

    def __init__(self, chain, n_start, per_round, check, coarse, t_req, t_check, progress) -> None:
        self.chain, self.per_round, self.check, self.coarse = chain, per_round, check, coarse
        self.t_req, self.t_check = t_req, t_check
        self.say = progress or (lambda msg: None)
        self.t0 = time.perf_counter()
        self.points = _grid(chain, n_start)
        self.iterations: list[dict] = []
        self.failed: set[float] = set()  # omegas not certified; a later round's grid only adds constraints

    def passes(self, L, P, grid) -> float:
        """The exchange step: where the check fails, its worst points join the solve grid."""
        margin, bad = dense_check(self.chain, P, L, ALPHA0, *grid, worst=self.per_round, below=self.t_check)
        self.points.extend(bad)
        return margin

    def certify(self, L, P, label):
        """Alternate A (tau, t with L fixed) and B (P, t) until the margin and the coarse check hold."""
        m, t_req = self.chain.m, self.t_req
        t_prev, iters = -np.inf, 12
        for it in range(iters):
            sol = _Solver(self.chain, ALPHA0, self.points, lambda_max(P))
            taus, _ = sol.step_multipliers(P, L, t_cap=4 * t_req)
            if taus is None:
                return None
            P_new, t = sol.step_lyapunov(L, taus, P)
            if P_new is None:
                return None
            P = P_new
            if t >= t_req:
                if self.passes(L, P, self.coarse) > self.t_check:
                    self.say(f"m={m} {label}: certified after {it + 1} iterations (margin {t:.3f})")
                    return P
            elif it >= 4 and t + (iters - 1 - it) * max(t - t_prev, 0.0) < t_req:
                break  # at its current rate of progress the margin cannot reach t_req
            t_prev = t
        self.say(f"m={m} {label}: not certified")
        return None

    def certified(self, w, label):
        """(omega, L, P) when the pole-placement member at omega is certified, else None.  An omega
        that failed is not tried again in a later round: its grid only adds constraints, so the
        omega could only be harder (the search's rule; the certificate is the dense check's)."""
        if w in self.failed:
            self.say(f"m={self.chain.m} {label} omega {w:.4g}: not certified on a smaller grid before")
            return None
        L, P = initial_guess(self.chain, omega=w)
        P = self.certify(L, P, f"{label} omega {w:.4g} ({len(self.points)} points)")
        if P is None:
            self.failed.add(w)
        return None if P is None else (w, L, P)

    def floor(self, omegas, start: int, refine: int, label: str):
        """Down the grid from ``start`` to the first omega that cannot be certified, then ``refine``
        bisections (in log omega) between it and the last certified one: the slowest certified."""
        best = fail = None
        for w in omegas[start:]:
            got = self.certified(w, label)
            if got is None:
                fail = w
                break
            best = got
        if best is None:
            return None
        for _ in range(refine if fail is not None else 0):
            mid = float(np.sqrt(best[0] * fail))
            got = self.certified(mid, f"{label} bisection")
            best, fail = (got, fail) if got is not None else (best, mid)
        return best

    def run(self, omegas, rounds: int, refine: int):
        """(omega, L, P, dense-check margin) of the certified winner; TuningError if there is none."""
        m, check, t_check = self.chain.m, self.check, self.t_check
        best, start, margin = None, 0, -np.inf
        for rnd in range(1, rounds + 1):
            best = self.floor(omegas, start, refine, f"round {rnd}")
            if best is None:
                break
            w, L, P = best
            margin = self.passes(L, P, check)
            self.iterations.append(
                {
                    "round": rnd,
                    "omega": w,
                    "points": len(self.points),
                    "check_margin": margin,
                    "time_s": round(time.perf_counter() - self.t0, 3),
                }
            )
            self.say(f"m={m} round {rnd}: omega {w:.4g}, dense check on {check[0]}x{check[1]} x2: margin {margin:.4g}")
            if margin > t_check:
                break
            P = self.certify(L, P, f"round {rnd} omega {w:.4g} on the refined grid")
            margin = self.passes(L, P, check) if P is not None else -np.inf
            if margin > t_check:
                break
            faster = [i for i, o in enumerate(omegas) if o > w]
            best, start = None, faster[-1] if faster else 0  # resume one grid omega faster, on the refined grid
        if best is None or margin <= t_check:
            raise TuningError(f"no certified gain for m={m}, mu={self.chain.mu} ({self.iterations})")
        w, L, _ = best
        return w, L, P, margin


def tune(
    m: int = 4,
    mu: float = 0.02,
    alpha: float | None = 40.0,
    t_max: float | None = None,
    n_start: int = 10,
    rounds: int = 6,
    per_round: int = 12,
    check: tuple[int, int] = (160, 160),
    coarse: tuple[int, int] = (40, 40),
    t_req: float = 0.02,
    t_check: float = 0.005,
    solver: str = "CLARABEL",
    omegas: tuple[float, ...] = tuple(8.0 * 0.88**k for k in range(16)),
    refine: int = 2,
    noise_amplitude: float = 1e-3,
    h: float = 1e-3,
    progress=None,
) -> TuneResult:
    """Certified gains for the m-chain differentiator with settling time T_max = 2 / (alpha nu).

    At the reference scale alpha0 = 1 the gains are searched along the pole-placement family
    L_j(omega) = binom(m, j) omega^j, from the fastest ``omegas`` down: each is certified by
    alternating the two LMIs with L fixed (the multipliers tau, then P), checked on a coarse grid
    whose failures refine the solve grid (the exchange step of Algorithm 1).  The noise figure of
    the gains at the target alpha (RMS of the top estimate for uniform noise of ``noise_amplitude``
    redrawn every ``h``, noise.py) falls with omega, so the slowest certified omega is the
    noise-optimal member; the search stops at the first omega that cannot be certified (the floor)
    and bisects ``refine`` times (in log omega) between it and the last certified one, so the result
    moves by a few per cent, not a whole grid step, when a machine's solver rounds differently.  The
    winner must pass the dense check (``check``), or the grid is refined and the search resumes from
    the next faster grid omega.
    """
    if (alpha is None) == (t_max is None):
        raise TuningError("give exactly one of alpha and t_max")
    chain = Chain(int(m), float(mu))
    if alpha is None:
        if not t_max > 0:
            raise TuningError(f"t_max must be > 0, got {t_max}")
        alpha = chain.alpha_for(t_max)
    if not (alpha > 0 and np.isfinite(alpha)):
        raise TuningError(f"alpha must be a positive number, got {alpha}")
    if solver != "CLARABEL":
        raise TuningError(f"the tuner solves its LMIs with CLARABEL, not {solver}")
    require_solver()
    search = _Search(chain, n_start, per_round, check, coarse, t_req, t_check, progress)
    w, L, P, margin = search.run(omegas, rounds, refine)
    s = alpha / ALPHA0
    L_out, P_out = scale(L, P, s)
    return TuneResult(
        m=m,
        mu=mu,
        alpha=float(alpha),
        T_max=chain.settling_bound(alpha),
        L=L_out.tolist(),
        P=P_out.tolist(),
        feasible=True,
        solver=solver,
        time_s=round(time.perf_counter() - search.t0, 3),
        margin=float(margin * s),
        solve_grid=[n_start, n_start],
        solve_points=len(search.points),
        check_grid=list(check),
        iterations=search.iterations,
        lambda_max=lambda_max(P_out),
        noise_amplitude=noise_amplitude,
        h=h,
        omega=float(w * s),
        noise_figure=top_estimate_noise(scale(L, None, s)[0], mu, noise_amplitude, h),  # at the target alpha
        noise_rms=simulated_top_estimate_noise(L_out, mu, noise_amplitude, h),
    )


def ssv_parameters(certs: list[dict]) -> dict:
    """The differentiator FMU's parameters for certified channels (m = 4 -> L[..], m = 2 -> L_psi[..])."""
    from ..core.differentiator import GAIN_GROUPS, VARIABLES
    from ..fmu.declaration import gain_names

    out: dict = {}
    for c in certs:
        key = GAIN_GROUPS.get(c["m"])
        if key is None:
            raise TuningError(f"the differentiator FMU has channels with m = 4 and m = 2, not {c['m']}")
        out.update({n: float(v) for n, v in zip(gain_names(VARIABLES, key), c["L"], strict=True)})
    mus = {c["mu"] for c in certs}
    if len(mus) != 1:
        raise TuningError(f"all channels share one mu in the FMU; got {sorted(mus)}")
    out["mu"] = certs[0]["mu"]
    out["alpha"] = min(c["alpha"] for c in certs)
    return out
