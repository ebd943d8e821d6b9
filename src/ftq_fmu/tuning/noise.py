"""Noise figure of the differentiator: how much measurement noise reaches its top estimate.

The estimate the controller is most sensitive to is the top one, z_m (the jerk for m = 4, the yaw
rate for m = 2).  For a noise level that is small against the signal, eq. (12) acts on the noise
through its linearisation at |sigma| = sd: the injection's slope is

    dG_i/dsigma = 1/2 L_i ((1 - rt_i) |sigma|^-rt_i + (1 + rt_i) |sigma|^rt_i),

and the scheme the FMU runs (backward Euler over the communication step h, measurement held) is the
linear recursion

    (I - h (A - l C)) z_{k+1} = z_k + h l n_k,     n_k white, variance sd^2,

whose stationary covariance X = Phi X Phi^T + sd^2 Gamma Gamma^T (a discrete Lyapunov equation)
gives the RMS of z_m: its H2 norm from the noise to z_m, times sd.  Uniform noise on [-a, a] (the
plant's) has sd = a / sqrt(3).  ``tests/test_tuner.py`` checks the figure against a simulation of
the nonlinear differentiator.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.linalg import LinAlgWarning, solve_discrete_lyapunov

from ..core.differentiator import homogeneity_exponents


def top_estimate_noise(L, mu: float, amplitude: float = 1e-3, h: float = 1e-3) -> float:
    """RMS of the top estimate z_m for uniform white noise on [-amplitude, amplitude] redrawn every h."""
    L = np.asarray(L, dtype=float)
    m = len(L)
    sd = amplitude / np.sqrt(3.0)
    if sd == 0.0:
        return 0.0
    rt = np.array(homogeneity_exponents(m, mu))
    slope = 0.5 * L * ((1.0 - rt) * sd**-rt + (1.0 + rt) * sd**rt)
    A = np.diag(np.ones(m - 1), 1)
    F = A - np.outer(slope, np.eye(m)[0])
    Phi = np.linalg.inv(np.eye(m) - h * F)  # backward Euler, the scheme certified gains run with
    Gam = h * Phi @ slope
    if np.max(np.abs(np.linalg.eigvals(Phi))) >= 1.0:
        return float("inf")
    S = np.diag(h ** np.arange(m, dtype=float))  # z_j h^(j-1): comparable magnitudes, well conditioned
    Si = np.diag(h ** -np.arange(m, dtype=float))
    g = S @ Gam
    with warnings.catch_warnings():  # ill-conditioned at high gains even scaled; tests/test_tuner.py checks it
        warnings.simplefilter("ignore", LinAlgWarning)
        X = solve_discrete_lyapunov(S @ Phi @ Si, sd**2 * np.outer(g, g))
    return float(np.sqrt(max(X[m - 1, m - 1], 0.0)) / h ** (m - 1))


def simulated_top_estimate_noise(
    L,
    mu: float,
    amplitude: float = 1e-3,
    h: float = 1e-3,
    steps: int = 6000,
    seed: int = 1,
) -> float:
    """The same figure measured: the nonlinear differentiator (12) fed uniform noise, RMS of z_m over
    the last 5/6 of ``steps`` steps (what the tuner reports)."""
    from ..core.differentiator import ChainDifferentiator

    d = ChainDifferentiator(L, mu, method="implicit_euler")
    noise = np.random.default_rng(seed).uniform(-amplitude, amplitude, steps)
    top = np.empty(steps)
    for k in range(steps):
        d.step(float(noise[k]), 0.0, h)
        top[k] = d.z[-1]
    return float(np.sqrt(np.mean(top[steps // 6 :] ** 2)))
