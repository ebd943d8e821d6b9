"""Matrix inequalities for tuning the fixed-time differentiator of Sec. 4.1 (see DERIVATION.md).

The error of one channel, e = z - z_hat, obeys (13) without disturbance or noise:

    de/dt = A e - G(C e),  G_i(s) = 1/2 L_i (|s|^(1 - rt_i) + |s|^(1 + rt_i)) sign(s),  rt_i = i nu,

with nu = mu / (1 + (m - 1) mu), A the m-chain and C = e_1^T.  Two formulations live here:

- ``literal_conditions``: Theorem 4.1 (14)-(16) with Proposition 4.1 (18)-(22) as printed, with
  the transcription fixed (P A + A^T P; Y a row, L = -P^{-1} Y^T), for a report on feasibility;
- the corrected formulation: an implicit Lyapunov function Q(V, e) = e^T D(V^-1) P D(V^-1) e - 1
  with the weights of the 0-limit (V <= 1) and of the infinity-limit (V >= 1).  On each slice
  |eps_1| = lambda of the unit P-ellipsoid the injection is exactly the diagonal gain
  K(lambda, gamma) L (gamma = V^2 or V^-2 in (0, 1]); the slice constraint enters by the S-procedure,
  M(lambda, gamma) + tau (C^T C - lambda^2 P) <= 0, which is lossless for one quadratic equality.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..core.differentiator import homogeneity_exponents, settling_time_bound

PIECES = (0, 1)  # 0: the 0-limit (V <= 1), 1: the infinity-limit (V >= 1)


@dataclass(frozen=True)
class Chain:
    """A chain of m integrators observed through its first state, with homogeneity parameter mu."""

    m: int
    mu: float

    def __post_init__(self) -> None:
        if self.m < 1:
            raise ValueError(f"m must be >= 1, got {self.m}")
        if not 0.0 < self.mu < 1.0:
            raise ValueError(f"mu must lie in (0, 1), got {self.mu}")

    @cached_property
    def nu(self) -> float:
        """The homogeneity degree nu = mu / (1 + (m - 1) mu) = rt_1 (the differentiator's own)."""
        return homogeneity_exponents(self.m, self.mu)[0]

    @cached_property
    def idx(self) -> np.ndarray:
        return np.arange(1, self.m + 1, dtype=float)

    @cached_property
    def A(self) -> np.ndarray:
        return np.diag(np.ones(self.m - 1), 1)

    @cached_property
    def C(self) -> np.ndarray:
        c = np.zeros((1, self.m))
        c[0, 0] = 1.0
        return c

    @cached_property
    def CC(self) -> np.ndarray:
        return self.C.T @ self.C

    @cached_property
    def rt(self) -> np.ndarray:
        """rt_i = i nu: the exponents of eq. (12), as the differentiator computes them."""
        return np.array(homogeneity_exponents(self.m, self.mu))

    def H(self, piece: int) -> np.ndarray:
        """Dilation weights: 0-limit r_1 = 1 - (i - 1) nu, infinity-limit r_2 = 1 + (i - 1) nu (paper's H_i)."""
        sign = -1.0 if piece == 0 else 1.0
        return np.diag(1.0 + sign * (self.idx - 1.0) * self.nu)

    def K(self, piece: int, lam, gam) -> np.ndarray:
        """Diagonal of the injection gain on the slice |eps_1| = lam (arrays broadcast; last axis i).

        0-limit: 1/2 (lam^-rt + (gam lam)^rt); infinity-limit: 1/2 ((gam / lam)^rt + lam^rt).
        """
        lam = np.asarray(lam, dtype=float)[..., None]
        gam = np.asarray(gam, dtype=float)[..., None]
        rt = self.rt
        if piece == 0:
            return 0.5 * (lam ** (-rt) + (gam * lam) ** rt)
        return 0.5 * ((gam / lam) ** rt + lam**rt)

    def settling_bound(self, alpha: float) -> float:
        """T_max = 2 (1 + (m - 1) mu) / (alpha mu) = 2 / (alpha nu) (the differentiator's own)."""
        return settling_time_bound(self.m, self.mu, alpha)

    def alpha_for(self, t_max: float) -> float:
        """The alpha whose settling bound is ``t_max``."""
        return settling_time_bound(self.m, self.mu, 1.0) / t_max


def slice_matrices(chain: Chain, P: np.ndarray, L: np.ndarray, alpha: float, piece: int, lam, gam):
    """M(lam, gam) = P F + F^T P + alpha (H P + P H) with F = A - K L C, and N = C^T C - lam^2 P."""
    lam = np.asarray(lam, dtype=float)
    k = chain.K(piece, lam, gam)  # (..., m)
    KL = k * L  # (..., m)
    F = chain.A - KL[..., :, None] * chain.C[0][None, :]
    H = chain.H(piece)
    M = P @ F + np.swapaxes(F, -1, -2) @ P + alpha * (H @ P + P @ H)
    N = chain.CC - (lam**2)[..., None, None] * P
    return M, N


def _inv_sqrt(P: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(P)
    return V @ np.diag(w**-0.5) @ V.T


def _whitened(S: np.ndarray, X: np.ndarray) -> np.ndarray:
    """S X S, symmetrised (X in coordinates where the unit P-ellipsoid is the unit sphere, S = P^-1/2)."""
    Y = S @ X @ S
    return 0.5 * (Y + np.swapaxes(Y, -1, -2))


def slice_margins(chain: Chain, P, L, alpha, piece: int, lam, gam, newton: int = 100) -> np.ndarray:
    """Exact margin on each slice: -max e^T M(lam, gam) e over {e^T P e = 1, e_1 = lam} (DERIVATION.md, Secs. 3, 6).

    Positive means e^T M e < 0 on the slice (the ILF decreases at least at rate alpha there).  In
    v = P^1/2 e the slice is {|v| = 1, c.v = lam} with c = P^-1/2 C^T (|c| = lambda_max(P)), so
    v = a c/|c| + y with a = lam / |c| and y in the plane orthogonal to c, |y| = r = sqrt(1 - a^2):
    a trust-region problem, max y^T B y + 2 g.y on |y| = r.  Its solution y = (sigma - B)^-1 g,
    sigma >= the top eigenvalue of B, is the root of the secular equation |y(sigma)| = r, found by
    Newton's method on 1/|y| (increasing and concave, so the iterates rise to the root from the
    left).  One small eigendecomposition per point and a few vector operations, where the
    S-procedure's minimisation over tau (``sprocedure_margins``, the same number) needs 48.
    """
    M, _ = slice_matrices(chain, P, L, alpha, piece, lam, gam)
    S = _inv_sqrt(P)
    Mn = _whitened(S, M)
    c = S @ chain.C[0]
    kappa = float(np.linalg.norm(c))
    Q = np.linalg.svd((c / kappa)[None, :])[2]  # an orthonormal basis: Q[0] = +-c/|c|, Q[1:] orthogonal to it
    R = Q @ Mn @ Q.T
    mu, B, g0 = R[..., 0, 0], R[..., 1:, 1:], R[..., 1:, 0]
    a = np.clip(np.asarray(lam, dtype=float) / kappa, 0.0, 1.0)
    r2 = 1.0 - a * a
    b, U = np.linalg.eigh(B)  # ascending: b[..., -1] is the top
    h2 = (np.einsum("...ji,...j->...i", U, g0) * a[..., None]) ** 2
    d = b[..., -1:] - b  # >= 0, zero for the top
    r = np.sqrt(r2)
    live = (r2 > 0)[..., None] & (h2 > 0)  # at the tip (r = 0) the slice is one point and y = 0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        lo = np.where(r > 0, np.sqrt(h2[..., -1]) / r, 0.0)  # the root delta = sigma - b_top lies in [lo, hi]
        hi = np.where(r > 0, np.sqrt(h2.sum(axis=-1)) / r, 0.0)
        # Newton on psi = 1/|y| - 1/r (psi' = -phi' / (2 phi^1.5)), bisection where it leaves [lo, hi];
        # each point stops where its step is below 1e-12 of delta (the value is stationary in delta at
        # the root: its error is second order), and the later steps run on the points still moving
        shape = h2.shape[:-1]  # the points (lambda and gamma broadcast)
        act = np.flatnonzero(np.broadcast_to(r > 0, shape))
        delta, lo, hi, rf, r2f = (np.broadcast_to(v, shape).flatten() for v in (lo, lo, hi, r, r2))  # copies
        h2f, df, livef = (v.reshape(-1, v.shape[-1]) for v in (h2, d, live))
        for _ in range(newton):
            if not len(act):
                break
            x, hh, dd, lv = delta[act], h2f[act], df[act], livef[act]
            q = np.where(lv, hh / (x[:, None] + dd) ** 2, 0.0)
            phi = q.sum(axis=-1)  # |y|^2, decreasing in delta
            left = phi > r2f[act]
            lo[act], hi[act] = np.where(left, x, lo[act]), np.where(left, hi[act], x)
            dphi = -2.0 * np.where(lv, q / (x[:, None] + dd), 0.0).sum(axis=-1)
            new = x + (phi**-0.5 - 1.0 / rf[act]) * 2.0 * phi**1.5 / dphi
            new = np.where((new >= lo[act]) & (new <= hi[act]), new, 0.5 * (lo[act] + hi[act]))
            moving = ~(np.abs(new - x) <= 1e-12 * np.abs(new))
            delta[act[moving]] = new[moving]
            act = act[moving]
        delta = np.where(r > 0, delta.reshape(shape), 0.0)
        tail = np.where(live, h2 / (delta[..., None] + d), 0.0).sum(axis=-1)
    top = a * a * mu + (b[..., -1] + delta) * r2 + tail
    return -top


def sprocedure_margins(chain: Chain, P, L, alpha, piece: int, lam, gam, iters: int = 48) -> np.ndarray:
    """The S-procedure side of ``slice_margins``: -min_tau lambda_max(P^-1/2 (M + tau N) P^-1/2).

    The same number by the dual route (DERIVATION.md, Sec. 3), kept as the second computation the
    tests compare ``slice_margins`` with.  The minimisation over tau (a convex function of tau) runs
    for all points at once, by golden-section search in u with tau = sinh(u) (|tau| up to 1e15).
    """
    M, N = slice_matrices(chain, P, L, alpha, piece, lam, gam)
    S = _inv_sqrt(P)
    Mn, Nn = _whitened(S, M), _whitened(S, N)

    def f(u):
        return np.linalg.eigvalsh(Mn + np.sinh(u)[..., None, None] * Nn)[..., -1]

    shape = Mn.shape[:-2]
    a, b = np.full(shape, -35.0), np.full(shape, 35.0)
    g = (np.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iters - 1):  # one new evaluation per step: the other interior point is reused
        left = fc < fd  # the minimum of a unimodal function lies in [a, d] or in [c, b]
        a, b = np.where(left, a, c), np.where(left, d, b)
        x = np.where(left, b - g * (b - a), a + g * (b - a))
        fx = f(x)
        c, fc, d, fd = (np.where(left, x, d), np.where(left, fx, fd), np.where(left, c, x), np.where(left, fc, fx))
    return -np.minimum(fc, fd)


def limit_margins(chain: Chain, P, alpha) -> list[float]:
    """The lambda -> 0 limit of each piece: the slice tends to eps_1 = 0, where the injection vanishes
    (lam K(lam) -> 0 because m nu < 1), leaving E^T (P A + A^T P + alpha (H P + P H)) E < 0."""
    E = np.eye(chain.m)[:, 1:]
    S = _inv_sqrt(E.T @ P @ E)
    return [float(-np.linalg.eigvalsh(S @ limit_matrix(chain, P, alpha, piece) @ S)[-1]) for piece in PIECES]


def limit_matrix(chain: Chain, P, alpha, piece: int) -> np.ndarray:
    """E^T (P A + A^T P + alpha (H P + P H)) E on E = span(e_2..e_m): M on the lambda -> 0 limit slice."""
    E = np.eye(chain.m)[:, 1:]
    H = chain.H(piece)
    return E.T @ (P @ chain.A + chain.A.T @ P + alpha * (H @ P + P @ H)) @ E


def scale(L, P, s: float):
    """The certificate at alpha -> s alpha (DERIVATION.md, Sec. 5): L_j -> L_j s^j and P -> S P S with
    S = diag(s^-(j-1)); margins scale by s and T_max by 1/s.  ``P`` may be None."""
    j = np.arange(1, len(L) + 1)
    L = np.asarray(L, dtype=float) * s**j
    if P is None:
        return L, None
    S = np.diag(s ** -(j - 1.0))
    return L, S @ np.asarray(P, dtype=float) @ S


def lambda_max(P) -> float:
    """The largest |eps_1| on the unit ellipsoid eps^T P eps = 1: sqrt((P^-1)_11)."""
    return float(np.sqrt(np.linalg.inv(P)[0, 0]))
