"""The committed differentiator gains against their certificates, checked independently of the LMIs.

The certificate (DERIVATION.md) claims dV/dt <= -alpha V^(1-nu) for V <= 1 and <= -alpha V^(1+nu)
for V >= 1, V the implicit Lyapunov function Q(V, e) = e^T D(V^-1) P D(V^-1) e - 1 = 0.  Here V is
computed by bisection from its definition and differentiated by a central finite difference along
the error dynamics (13), de/dt = A e - G(e_1) with the injection of core/differentiator.py: nothing
of tuning/lmi.py is used.
"""

import numpy as np
import pytest

from ftq_fmu.core.differentiator import homogeneity_exponents, injection
from ftq_fmu.systems import SSP_DIR
from ftq_fmu.tuning import certificate
from ftq_fmu.tuning.lmi import Chain
from sspmaster.ssp.reader import read_ssv

SET = SSP_DIR / "parameters" / "differentiator.ssv"


def load(m, stem="differentiator"):
    return certificate.read(certificate.path_for(SSP_DIR / "parameters" / f"{stem}.ssv", m))


def weights(m, nu, big):
    """r0_i = 1 - (i-1) nu where e^T P e <= 1, r_inf_i = 1 + (i-1) nu elsewhere (per state, broadcast)."""
    i = np.arange(m)
    return np.where(big[:, None], 1.0 + i * nu, 1.0 - i * nu)


def implicit_V(E, P, nu):
    """V solving e^T D(V^-1) P D(V^-1) e = 1 for each row e of E (bisection on log V)."""
    m = P.shape[0]
    big = np.einsum("ki,ij,kj->k", E, P, E) > 1.0
    r = weights(m, nu, big)
    lo, hi = np.full(len(E), -120.0), np.full(len(E), 120.0)
    for _ in range(200):
        u = 0.5 * (lo + hi)
        eps = E * np.exp(-u[:, None] * r)
        q = np.einsum("ki,ij,kj->k", eps, P, eps)
        lo, hi = np.where(q > 1.0, u, lo), np.where(q > 1.0, hi, u)
    return np.exp(0.5 * (lo + hi))


def error_rhs(E, L, rt):
    out = np.empty_like(E)
    for k, e in enumerate(E):
        g = injection(e[0], L, rt)
        out[k] = np.append(e[1:], 0.0) - np.array(g)
    return out


def random_states(P, nu, n, rng, decades=24):
    """States with V log-uniform over `decades` decades around 1, on random directions of the P-ellipsoid,
    half of them with |eps_1| / lambda_max log-uniform (the slices near e_1 = 0 matter most)."""
    m = P.shape[0]
    W = rng.normal(size=(n, m))
    W[: n // 2, 0] *= np.geomspace(1e-6, 1.0, n // 2)
    eps = W / np.sqrt(np.einsum("ki,ij,kj->k", W, P, W))[:, None]
    V = 10.0 ** rng.uniform(-decades / 2, decades / 2, n)
    r = weights(m, nu, V > 1.0)
    return eps * V[:, None] ** r, V


def rate_ratio(P, L, mu, alpha, n=4000, seed=0):
    """-dV/dt / (alpha V^(1-+nu)) at n random states (>= 1 where the certificate holds)."""
    m = len(L)
    nu = Chain(m, mu).nu
    rng = np.random.default_rng(seed)
    E, V_true = random_states(P, nu, n, rng)
    V = implicit_V(E, P, nu)
    assert np.allclose(V, V_true, rtol=1e-9)
    rt = homogeneity_exponents(m, mu)
    F = error_rhs(E, L, rt)
    dt = (1e-5 * V ** np.where(V > 1.0, nu, -nu) / alpha)[:, None]  # 1e-5 of the certified decay time
    dV = (implicit_V(E + dt * F, P, nu) - implicit_V(E - dt * F, P, nu)) / (2 * dt[:, 0])
    return -dV / (alpha * V ** np.where(V > 1.0, 1.0 + nu, 1.0 - nu)), V


@pytest.mark.parametrize("m", [4, 2])
def test_finite_difference_of_the_implicit_V_meets_the_certified_rate(m):
    c = load(m)
    ratio, V = rate_ratio(np.array(c["P"]), np.array(c["L"]), c["mu"], c["alpha"])
    assert V.min() < 1e-11 and V.max() > 1e11  # 24 decades
    assert ratio.min() >= 1.0 - 1e-6, (ratio.min(), V[np.argmin(ratio)])


def test_finite_difference_check_catches_a_bad_gain():
    c = load(4)
    L = np.array(c["L"]) * np.array([1.0, 1.0, 1.0, 1e-2])
    ratio, _ = rate_ratio(np.array(c["P"]), L, c["mu"], c["alpha"])
    assert ratio.min() < 1.0


@pytest.mark.parametrize("m", [4, 2])
def test_certificate_files_match_the_parameter_set(m):
    c = load(m)
    p = {x.name: x.value for x in read_ssv(SET, str(SET))}
    key = "L" if m == 4 else "L_psi"
    assert [p[f"{key}[{i}]"] for i in range(1, m + 1)] == c["L"]
    assert p["mu"] == c["mu"] and p["alpha"] == c["alpha"] and p["method"] == c["method"]
    assert c["T_max"] == pytest.approx(2.0 * (1 + (m - 1) * c["mu"]) / (c["alpha"] * c["mu"]))
    assert c["margin"] > 0 and c["check_grid"][0] >= 10 * c["solve_grid"][0]


@pytest.mark.slow
@pytest.mark.parametrize("stem", ["differentiator", "differentiator_noise"])
@pytest.mark.parametrize("m", [4, 2])
def test_committed_certificates_pass_the_dense_check(m, stem):
    """Every parameter set the tuner wrote carries a certificate that its own check, rerun here, passes."""
    c = load(m, stem)
    res = certificate.check(c, grid=(200, 200))  # denser than the tuner's 160 x 160
    assert res["margin"] > 0, res
    assert res["margin"] == pytest.approx(c["margin"], rel=0.2)  # the tuner's margin has converged


def test_noise_set_is_the_certificate_scaled():
    for m in (4, 2):
        base = load(m)
        noise = load(m, "differentiator_noise")
        s = noise["alpha"] / base["alpha"]
        np.testing.assert_allclose(noise["L"], np.array(base["L"]) * s ** np.arange(1, m + 1), rtol=1e-12)
        assert noise["T_max"] == pytest.approx(base["T_max"] / s)
    p = {x.name: x.value for x in read_ssv(SSP_DIR / "parameters" / "differentiator_noise.ssv", "noise")}
    assert all(p[k] == 0.0 for k in p if k.endswith("_hat0"))  # the paper's zero initial errors
