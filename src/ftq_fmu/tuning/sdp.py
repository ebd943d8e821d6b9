"""A small LMI front end over Clarabel: minimise c.x subject to affine matrix inequalities.

The tuner's two sub-problems are many small (m x m) LMIs in a few variables.  Building them with
numpy and handing them to Clarabel directly costs milliseconds, where a modelling layer spends
seconds canonicalising the same few hundred 4 x 4 blocks on every call of the alternation.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from scipy import sparse


@functools.cache
def _svec_order(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rows, columns, scale) of Clarabel's PSD-triangle order for n x n matrices (computed once per n)."""
    iu, ju = np.triu_indices(n)
    order = np.lexsort((iu, ju))  # column-major over the upper triangle
    iu, ju = iu[order], ju[order]
    return iu, ju, np.where(iu == ju, 1.0, np.sqrt(2.0))


def svec(M: np.ndarray) -> np.ndarray:
    """Clarabel's PSD-triangle vector: the upper triangle, column by column, off-diagonals times sqrt 2."""
    iu, ju, scale = _svec_order(M.shape[-1])
    return M[..., iu, ju] * scale


@dataclass
class LmiProblem:
    """minimise c.x  s.t.  F0 + sum_k x_k F_k <= 0 (each block),  G x <= h,  A x = b.

    A block may name the few variables it involves (``nsd(F0, F, at)``): the multiplier step has one
    block per grid point in two of its ~230 variables, and is assembled sparse."""

    nvar: int
    blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)  # (F0, at, F), batched
    G: list[np.ndarray] = field(default_factory=list)
    h: list[float] = field(default_factory=list)
    Aeq: list[np.ndarray] = field(default_factory=list)
    beq: list[float] = field(default_factory=list)

    def nsd(self, F0: np.ndarray, F: np.ndarray, at=None) -> None:
        """Add F0 + sum_k x_at[k] F[k] <= 0 (symmetrised); ``at`` defaults to every variable.
        Many blocks at once: F0 (b, n, n), F (b, k, n, n), at (b, k) (or (k,), shared)."""
        F0, F = np.asarray(F0, dtype=float), np.asarray(F, dtype=float)
        if F0.ndim == 2:
            F0, F = F0[None], F[None]
        at = np.arange(self.nvar) if at is None else np.asarray(at, dtype=int)
        if at.ndim == 1:  # the same variables for every block
            at = np.broadcast_to(at, (F.shape[0], len(at)))
        if at.shape != F.shape[:2]:
            raise ValueError(f"{F.shape[1]} coefficient matrices for {at.shape[-1]} variables")
        self.blocks.append((0.5 * (F0 + np.swapaxes(F0, -1, -2)), at, 0.5 * (F + np.swapaxes(F, -1, -2))))

    def le(self, g: np.ndarray, h: float) -> None:
        self.G.append(np.asarray(g, dtype=float))
        self.h.append(float(h))

    def eq(self, a: np.ndarray, b: float) -> None:
        self.Aeq.append(np.asarray(a, dtype=float))
        self.beq.append(float(b))

    def _constraints(self):
        """(A (sparse, explicit zeros dropped), b, cones) of Clarabel's  A x + s = b,  s in cones."""
        import clarabel

        vals, ri, ci, rhs, cones = [], [], [], [], []
        row = 0
        linear = ((self.Aeq, self.beq, clarabel.ZeroConeT), (self.G, self.h, clarabel.NonnegativeConeT))
        for dense, bound, cone in linear:
            if dense:
                D = np.array(dense)
                r, k = np.nonzero(D)
                vals.append(D[r, k])
                ri.append(r + row)
                ci.append(k)
                rhs.append(np.array(bound))
                cones.append(cone(len(dense)))
                row += len(dense)
        for F0, at, F in self.blocks:  # s = -svec(F0) - sum x_k svec(F_k) in the PSD cone, block by block
            V = svec(F)  # (blocks, len(at), d)
            nb, d = V.shape[0], V.shape[2]
            blk, k, r = np.nonzero(V)
            vals.append(V[blk, k, r])
            ri.append(row + blk * d + r)
            ci.append(at[blk, k])
            rhs.append(-svec(F0).ravel())
            cones.extend(clarabel.PSDTriangleConeT(F0.shape[-1]) for _ in range(nb))
            row += nb * d
        A = sparse.csc_matrix((np.concatenate(vals), (np.concatenate(ri), np.concatenate(ci))), shape=(row, self.nvar))
        return A, np.concatenate(rhs), cones

    def solve(self, c: np.ndarray, tol: float | None = None) -> tuple[np.ndarray | None, str]:
        """(x, status); x is None unless Clarabel solved it (status 'Solved' or 'AlmostSolved').
        ``tol`` sets Clarabel's gap and feasibility tolerances (default 1e-8)."""
        import clarabel

        A, b, cones = self._constraints()
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        if tol is not None:
            settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
        solver = clarabel.DefaultSolver(
            sparse.csc_matrix((self.nvar, self.nvar)), np.asarray(c, float), A, b, cones, settings
        )
        sol = solver.solve()
        status = str(sol.status).split(".")[-1]
        if status not in ("Solved", "AlmostSolved"):
            return None, status
        return np.array(sol.x), status
