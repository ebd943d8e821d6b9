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
    """minimise c.x  s.t.  F0 + sum_k x_k F_k <= 0 (each block),  G x <= h,  A x = b."""

    nvar: int
    blocks: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)  # (F0 (n, n), F (nvar, n, n))
    G: list[np.ndarray] = field(default_factory=list)
    h: list[float] = field(default_factory=list)
    Aeq: list[np.ndarray] = field(default_factory=list)
    beq: list[float] = field(default_factory=list)

    def nsd(self, F0: np.ndarray, F: np.ndarray) -> None:
        """Add F0 + sum_k x_k F[k] <= 0 (symmetrised)."""
        self.blocks.append((0.5 * (F0 + F0.T), 0.5 * (F + np.swapaxes(F, -1, -2))))

    def le(self, g: np.ndarray, h: float) -> None:
        self.G.append(np.asarray(g, dtype=float))
        self.h.append(float(h))

    def eq(self, a: np.ndarray, b: float) -> None:
        self.Aeq.append(np.asarray(a, dtype=float))
        self.beq.append(float(b))

    def solve(self, c: np.ndarray) -> tuple[np.ndarray | None, str]:
        """(x, status); x is None unless Clarabel solved it (status 'Solved' or 'AlmostSolved')."""
        import clarabel

        rows, rhs, cones = [], [], []
        if self.Aeq:
            rows.append(np.array(self.Aeq))
            rhs.append(np.array(self.beq))
            cones.append(clarabel.ZeroConeT(len(self.Aeq)))
        if self.G:
            rows.append(np.array(self.G))
            rhs.append(np.array(self.h))
            cones.append(clarabel.NonnegativeConeT(len(self.G)))
        for F0, F in self.blocks:  # s = -svec(F0) - sum x_k svec(F_k) in the PSD cone
            rows.append(svec(F).T)
            rhs.append(-svec(F0))
            cones.append(clarabel.PSDTriangleConeT(F0.shape[0]))
        A = sparse.csc_matrix(np.vstack(rows))
        b = np.concatenate(rhs)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        solver = clarabel.DefaultSolver(
            sparse.csc_matrix((self.nvar, self.nvar)), np.asarray(c, float), A, b, cones, settings
        )
        sol = solver.solve()
        status = str(sol.status).split(".")[-1]
        if status not in ("Solved", "AlmostSolved"):
            return None, status
        return np.array(sol.x), status
