"""A computable error bound for Corollary 4.1: the differentiator under a persistent bounded disturbance.

Corollary 4.1 says only that the observer error of eq. (13) is input-to-state stable with respect to
the disturbance: ||z - z_hat|| <= gamma(c) for t >= T_max, gamma unspecified.  This module gives a
gamma one can compute and compare with a run.  **It is the gain of the differentiator's linear part,
checked against measurement; it is not a proof for the nonlinear observer** (eq. (12) with its
|sigma|^(1 -+ r) injection, integrated by implicit Euler at 1 ms).

The linear part.  ``ftq_fmu.stability`` linearises the injection at |sigma| = 1: G(sigma) ~ L sigma,
the linear high-gain observer with the same gains.  For one chain of m integrators its error obeys

    de/dt = F e + inputs,   F = A - L C,   C = e_1^T,

and the peak-to-peak gain from an input entering row j to the error e_k is the L1 norm of that
impulse response, ``g[k, j] = int_0^inf |e_k^T exp(F t) e_j| dt`` (``l1_gains``): for every input
with |w(t)| <= W, |e_k(t)| <= g[k, j] W (plus the decay of the initial error, negligible after
T_max: F's poles are near -98 rad/s), and a worst-case sign input attains it.

Where the disturbance enters (eqs. (9)-(10)).  In the paper's coordinates xi = Phi(x) (the
disturbance-free Lie derivatives: X, X', Phi_3 = g e3 - zeta n / m, Phi_4 = -(eta n + zeta n') / m,
n = R e3) the force F_x enters the X' row (d xi_2 / dt = X'' = xi_3 + F_x / m: "at X''"), the
moments the top row (through p, q in Phi_4), and the FL law's model mismatch the top row too:

    d eps / dt = F eps + e_2 F_x / m + e_m w,   eps = xi - z_hat,
    w = d xi_m / dt - v = b(x) - b(x_hat) + (Delta(x) - Delta(x_hat)) u_bar + d_m(t),

(v: the model input the differentiator is given).  What is measured is the error against the
plant's *true* derivatives zeta = [X, X', X'', X'''] = xi + [0, 0, F_x / m, F_x' / m] (the force
itself at the X'' row, its derivative at the X''' row), so per estimate order k = 0..m-1

    |e_k| <= (g[k, 1] + [k = 2]) sup|F_x| / m + [k = 3] sup|F_x'| / m + g[k, m-1] sup|w|   (``bound``),

(rows counted from 0; for psi, m = 2, the moments and the mismatch both enter the top row, there is
no force term).  sup|F| and sup|F'| come from the disturbance's own bound (``core.disturbance``:
|b| + |a| and 2 pi f |a|; a step has F' = 0 away from t_on, where the true X''' holds a Dirac that no
estimate follows and the comparison leaves out a few samples).  sup|w| is measured in the run
(``top_input``), as the top-row input the differentiator actually saw: it carries the disturbance's
direct part d_m (torques) and the mismatch the disturbance causes through the reconstruction (which
reads the whole of X'' as tilt), which has no a-priori bound here.

The measurement (``estimation_errors``).  The truth is the central differences of the plant's
output (``experiments.figure_data.true_derivative``); the estimate published at t_{k+1} has seen the
samples up to t_k (the Jacobi coupling's one-step lag, ``docs/EQUATIONS.md`` Sec. 7), so it is
compared with the truth at t_k; samples within ``k + 2`` steps of a switch-on time, where the
differences straddle the disturbance's step, are left out.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

#: chain order of each channel (X, Y, Z: 4; psi: 2) and the force acting along it
FORCE_OF = {"X": "Fx", "Y": "Fy", "Z": "Fz", "psi": None}


def error_matrix(gains) -> np.ndarray:
    """F = A - L C of the linear observer's error for one chain (A: the shift, C = e_1^T)."""
    m = len(gains)
    F = np.diag(np.ones(m - 1), 1)
    F[:, 0] -= np.asarray(gains, dtype=float)
    return F


def l1_gains(gains, rel_tol: float = 1e-13, points_per_tau: int = 400) -> np.ndarray:
    """g[k, j] = int_0^inf |e_k^T exp(F t) e_j| dt (m x m), by the trapezoid rule on a grid fine
    against the fastest pole, until exp(F t) has decayed below ``rel_tol`` of its peak."""
    F = error_matrix(gains)
    rates = np.abs(np.linalg.eigvals(F))
    dt = 1.0 / (points_per_tau * float(np.max(rates)))
    step = expm(F * dt)
    H = np.eye(len(gains))
    total = np.zeros_like(H)
    prev = np.abs(H)
    peak = 1.0
    for _ in range(10_000_000):
        H = step @ H
        cur = np.abs(H)
        total += 0.5 * (prev + cur) * dt
        prev = cur
        size = float(np.max(cur))
        peak = max(peak, size)
        if size < rel_tol * peak:
            return total
    raise ArithmeticError("the observer's error did not decay: A - L C is not Hurwitz")


def bound(gains, force: float, force_rate: float, top: float, mass: float) -> list[float]:
    """The bound of the module docstring on |e_k|, k = 0..m-1: ``force``, ``force_rate`` = sup|F|,
    sup|F'| along the channel (0 for psi), ``top`` = sup|w|, ``mass`` the quadrotor's."""
    g = l1_gains(gains)
    m = len(gains)
    out = []
    for k in range(m):
        b = g[k, m - 1] * top
        if m == 4:
            b += (g[k, 1] + (k == 2)) * force / mass + (k == 3) * force_rate / mass
        out.append(float(b))
    return out


def _derivatives(ts, ch: str, m: int) -> list[np.ndarray]:
    y = ts[f"plant.{ch}"]
    out = [y]
    for _ in range(m):
        out.append(np.gradient(out[-1], ts.time))
    return out


def _kept(t: np.ndarray, t_from: float, switches, width: float) -> np.ndarray:
    keep = (t >= t_from) & (t <= t[-1] - width)
    for s in switches:
        keep &= np.abs(t - s) > width
    return keep


def estimation_errors(ts, ch: str, estimate_names, t_from: float, switches=()) -> list[float]:
    """sup over t >= t_from of |estimate of order k - true k-th derivative| (module docstring)."""
    t = ts.time
    h = float(t[1] - t[0])
    truth = _derivatives(ts, ch, len(estimate_names))
    out = []
    for k, name in enumerate(estimate_names):
        e = ts[f"differentiator.{name}"][1:] - truth[k][:-1]
        keep = _kept(t[:-1], t_from, switches, (k + 2.5) * h)
        out.append(float(np.max(np.abs(e[keep]))))
    return out


def top_input(ts, ch: str, m: int, v_name: str, t_from: float, switches=()) -> float:
    """sup over t >= t_from of |w| = |y^(m) - v|: the top-row input the differentiator saw (module
    docstring; y^(m) by central differences, v the model input recorded beside it)."""
    t = ts.time
    h = float(t[1] - t[0])
    w = _derivatives(ts, ch, m)[m] - ts[v_name]
    keep = _kept(t, t_from, switches, (m + 2.5) * h)
    return float(np.max(np.abs(w[keep])))
