"""The LMI tuner: T_max, the dense check, independent verification by simulation, CLI and SSV."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ftq_fmu.core.differentiator import homogeneity_exponents, injection, settling_time_bound
from ftq_fmu.systems import SSP_DIR
from ftq_fmu.tuning import certificate
from ftq_fmu.tuning.lmi import Chain, lambda_max, limit_margins, scale, slice_margins, sprocedure_margins
from ftq_fmu.tuning.noise import simulated_top_estimate_noise
from ftq_fmu.tuning.tuner import TuningError, check_gammas, dense_check, tune
from sspmaster.ssp.reader import read_ssv


@pytest.fixture(scope="module")
def tuned4():
    return tune(m=4, mu=0.02, alpha=40.0)


@pytest.fixture(scope="module")
def tuned2():
    return tune(m=2, mu=0.02, alpha=40.0)


@pytest.mark.slow
def test_tmax_of_the_paper(tuned4):
    assert tuned4.T_max == pytest.approx(2.65)
    assert settling_time_bound(4, 0.02, 40.0) == pytest.approx(2.65)
    assert tune(m=2, mu=0.02, alpha=None, t_max=2.55).alpha == pytest.approx(40.0)


@pytest.mark.slow
def test_dense_check_passes_on_a_10x_grid(tuned4, tuned2):
    for r in (tuned4, tuned2):
        assert r.feasible and r.margin > 0
        assert r.check_grid[0] >= 10 * r.solve_grid[0] and r.check_grid[1] >= 10 * r.solve_grid[1]
        assert all(v > 0 for v in r.L)
        # re-check independently here, at the target alpha, on a different (denser in lambda) grid
        chain = Chain(r.m, r.mu)
        P, L = np.array(r.P), np.array(r.L)
        assert np.all(np.linalg.eigvalsh(P) > 0)
        assert dense_check(chain, P, L, r.alpha, 300, 40) > 0
        assert min(limit_margins(chain, P, r.alpha)) > 0


@pytest.mark.slow
def test_dense_check_detects_a_bad_gain(tuned4):
    chain = Chain(4, 0.02)
    P, L = np.array(tuned4.P), np.array(tuned4.L) * np.array([1, 1, 1, 1e-3])
    assert dense_check(chain, P, L, tuned4.alpha, 100, 20) < 0


def error_rhs(L, rt, linear):
    exps = (0.0,) * len(L) if linear else rt

    def f(t, e):
        g = injection(e[0], L, exps)
        return [(e[i + 1] if i + 1 < len(e) else 0.0) - g[i] for i in range(len(e))]

    return f


def settle(L, rt, e0, t_end, linear=False):
    """Settling time: the last time the error norm is >= 1e-6 (stiff solver, tight tolerances)."""
    sol = solve_ivp(
        error_rhs(L, rt, linear), (0.0, t_end), e0, method="LSODA", rtol=1e-9, atol=1e-13, dense_output=True
    )
    t = np.linspace(0.0, t_end, 20001)
    n = np.linalg.norm(sol.sol(t), axis=0)
    bad = np.nonzero(n >= 1e-6)[0]
    return t[bad[-1] + 1] if len(bad) and bad[-1] + 1 < len(t) else (0.0 if not len(bad) else np.inf)


@pytest.mark.slow
@pytest.mark.parametrize("which", ["tuned4", "tuned2"])
def test_simulated_settling_is_within_tmax(which, request):
    r = request.getfixturevalue(which)
    rt = homogeneity_exponents(r.m, r.mu)
    rng = np.random.default_rng(7)
    norms = np.geomspace(1e-3, 1e6, 50)
    times = []
    for nrm in norms:
        d = rng.normal(size=r.m)
        times.append(settle(r.L, rt, nrm * d / np.linalg.norm(d), 1.5 * r.T_max))
    assert max(times) <= r.T_max, (max(times), r.T_max)


@pytest.mark.slow
def test_linear_observer_settling_grows_with_the_error(tuned4):
    rt = homogeneity_exponents(4, 0.02)
    d = np.array([1.0, -0.5, 0.3, 0.2]) / np.linalg.norm([1.0, -0.5, 0.3, 0.2])
    lin = [settle(tuned4.L, rt, s * d, 10.0, linear=True) for s in (1e-2, 1e2, 1e6)]
    assert lin[0] < lin[1] < lin[2]


@pytest.mark.slow
def test_fresh_tune_is_certified_and_close_to_the_committed_one(tuned4, tuned2):
    """A fresh solve differs by CPU and solver build: compare margins and the noise figure, not digits."""
    for r in (tuned4, tuned2):
        committed = certificate.read(certificate.path_for(SSP_DIR / "parameters" / "differentiator.ssv", r.m))
        assert r.margin > 0 and committed["margin"] > 0
        assert r.noise_rms == pytest.approx(committed["noise_rms"], rel=0.5)


@pytest.mark.slow
def test_noise_figure_meets_the_target_and_matches_a_simulation(tuned4):
    """Target (issue 12): RMS jerk-estimate noise <= 110 m/s^3 for uniform noise 1e-3 at 1 ms (926 before)."""
    assert tuned4.noise_rms <= 110.0
    assert tuned4.noise_figure == pytest.approx(tuned4.noise_rms, rel=0.15)  # linearisation vs nonlinear run
    old = [4889.687492134582, 2146017.368898746, 267768848.9072774, 9745682451.40799]
    assert simulated_top_estimate_noise(old, 0.02) > 8 * tuned4.noise_rms


def test_check_samples_every_decade_of_gamma():
    """gamma^rt goes from 0 to ~0.9 on gamma in (0, 0.02): the check must sample there, down to 1e-24."""
    g = check_gammas(Chain(4, 0.02), 160)
    assert g[0] == 0.0 and g.max() == 1.0
    decades = np.floor(np.log10(g[g > 0]))
    assert set(range(-24, 0)) <= set(decades.astype(int).tolist())


@pytest.mark.slow
def test_scaling_invariance(tuned4):
    chain = Chain(4, 0.02)
    s = 4.0  # alpha -> alpha / s, L_j -> L_j / s^j, P -> S P S
    j = np.arange(1, 5)
    L = np.array(tuned4.L) / s**j
    S = np.diag(s ** (j - 1.0))
    P = S @ np.array(tuned4.P) @ S
    assert lambda_max(P) == pytest.approx(tuned4.lambda_max)
    a = slice_margins(chain, np.array(tuned4.P), np.array(tuned4.L), 40.0, 0, 0.5, 0.3)
    b = slice_margins(chain, P, L, 10.0, 0, 0.5, 0.3)
    assert a == pytest.approx(s * b, rel=1e-6)


@pytest.mark.slow
def test_cli_json_and_errors(tmp_path):
    out = tmp_path / "r.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "ftq_fmu.tuning.cli",
            "--m",
            "2",
            "--mu",
            "0.02",
            "--alpha",
            "40",
            "--json",
            str(out),
            "--ssv",
            str(tmp_path / "d.ssv"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(out.read_text())
    assert {"m", "mu", "alpha", "T_max", "L", "P", "feasible", "solver", "time_s"} <= set(data)
    assert "certified after" in proc.stderr  # progress lines
    assert "RMS of the top estimate" in proc.stdout
    p = {x.name: x.value for x in read_ssv(tmp_path / "d.ssv", "d.ssv")}
    assert p["L_psi[1]"] == data["L"][0]
    cert = json.loads((tmp_path / "d.m2.cert.json").read_text())  # the certificate next to the set
    assert cert["L"] == data["L"] and cert["margin"] > 0 and cert["method"] == "implicit_euler"
    for bad in (["--m", "3"], ["--mu", "1.5"], ["--tmax", "-1"], ["--alpha", "x"]):
        proc = subprocess.run([sys.executable, "-m", "ftq_fmu.tuning.cli", *bad], capture_output=True, text=True)
        assert proc.returncode == 2 and "error" in proc.stderr.lower(), bad


def test_bad_arguments():
    with pytest.raises(TuningError):
        tune(m=4, alpha=None, t_max=None)
    with pytest.raises(ValueError):
        tune(m=4, mu=0.0)


@pytest.mark.parametrize("m", [4, 2])
@pytest.mark.parametrize("piece", [0, 1])
def test_the_tuners_injection_gain_is_the_differentiators_injection(m, piece):
    """On gamma = 1 the LMI slices' diagonal gain K(lam) is eq. (12)'s injection at sigma = lam, divided
    by L sigma: the certificate and the observer share one injection."""
    chain = Chain(m, 0.02)
    L = np.arange(1.0, m + 1.0) * 3.0
    for lam in (1e-6, 0.3, 1.0, 7.0, 1e5):
        expected = np.array(injection(lam, L, homogeneity_exponents(m, 0.02))) / (L * lam)
        np.testing.assert_allclose(chain.K(piece, lam, 1.0), expected, rtol=1e-12)


def _stored(m):
    cert = certificate.read(SSP_DIR / "parameters" / f"differentiator.m{m}.cert.json")
    return Chain(m, cert["mu"]), np.array(cert["P"]), np.array(cert["L"]), cert["alpha"]


@pytest.mark.parametrize("m", [4, 2])
@pytest.mark.parametrize("piece", [0, 1])
def test_slice_margin_equals_the_s_procedures(m, piece):
    """The direct maximum over the slice (trust-region secular equation) and the S-procedure's
    minimisation over tau are the two sides of one lossless duality: the same number inside the
    slice range (at the tip and at lambda -> 0 the golden search's tau runs to 1e15 and rounds)."""
    chain, P, L, alpha = _stored(m)
    lam_hi = lambda_max(P)
    LL, GG = np.meshgrid(np.geomspace(1e-6, 0.999, 25) * lam_hi, check_gammas(chain, 20), indexing="ij")
    direct = slice_margins(chain, P, L, alpha, piece, LL, GG)
    dual = sprocedure_margins(chain, P, L, alpha, piece, LL, GG)
    np.testing.assert_allclose(direct, dual, rtol=1e-7, atol=1e-9 * np.abs(dual).max())


@pytest.mark.parametrize("m", [4, 2])
def test_slice_margin_is_the_maximum_on_the_slice(m):
    """Independent truth: points of the slice itself.  No sampled point of the slice is above the
    maximum, and a local maximisation from the best sample reaches it (to 1e-9)."""
    from scipy.optimize import minimize

    from ftq_fmu.tuning.lmi import slice_matrices

    chain, P, L, alpha = _stored(m)
    w, V = np.linalg.eigh(P)
    S = V @ np.diag(w**-0.5) @ V.T
    c = S @ chain.C[0]
    kappa = np.linalg.norm(c)
    basis = np.linalg.svd((c / kappa)[None, :])[2][1:]  # the plane orthogonal to c
    rng = np.random.default_rng(7)
    for piece, rel, gam in [(0, 0.5, 0.3), (1, 0.5, 0.3), (0, 1e-3, 0.0), (1, 0.97, 1.0), (0, 1.0, 0.6)]:
        lam = rel * lambda_max(P)
        M, _ = slice_matrices(chain, P, L, alpha, piece, lam, gam)
        Mn = S @ M @ S
        a = min(lam / kappa, 1.0)
        r = np.sqrt(1.0 - a * a)

        def value(y, a=a, r=r, Mn=Mn):
            y = np.atleast_2d(y)
            v = a * c / kappa + r * (y / np.linalg.norm(y, axis=1)[:, None]) @ basis
            return np.einsum("ij,jk,ik->i", v, Mn, v)

        top = -float(slice_margins(chain, P, L, alpha, piece, lam, gam))
        ys = rng.normal(size=(20000, m - 1))
        sampled = value(ys)
        assert sampled.max() <= top + 1e-9 * abs(top)
        y0 = ys[sampled.argmax()]
        opts = {"xatol": 1e-12, "fatol": 1e-14}
        found = -minimize(lambda y, value=value: -value(y)[0], y0, method="Nelder-Mead", options=opts).fun
        assert found == pytest.approx(top, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("m", [4, 2])
def test_slice_margin_tends_to_the_limit_margin(m):
    """As lambda -> 0 the slice tends to eps_1 = 0: the margin tends to ``limit_margins`` (computed on
    the subspace directly), for every gamma."""
    chain, P, L, alpha = _stored(m)
    for piece, limit in zip((0, 1), limit_margins(chain, P, alpha), strict=True):
        got = slice_margins(chain, P, L, alpha, piece, 1e-24 * lambda_max(P), np.array([0.0, 1e-12, 0.5, 1.0]))
        np.testing.assert_allclose(got, limit, rtol=1e-9)


@pytest.mark.parametrize("m", [4, 2])
def test_the_multiplier_step_finds_the_exact_slice_margin(m):
    """Step A (the LMI in the multipliers tau and t, assembled sparse: each block names its two
    variables) maximises t; by the lossless S-lemma its optimum is the smallest exact slice margin
    on the grid, which ``slice_margins`` computes with no solver.  The same blocks written out dense
    give Clarabel the same matrix and the same answer."""
    from ftq_fmu.tuning.lmi import slice_matrices
    from ftq_fmu.tuning.sdp import LmiProblem
    from ftq_fmu.tuning.tuner import _grid, _Solver

    chain, P, L, alpha = _stored(m)
    L, P = scale(L, P, 1.0 / alpha)  # at the search's scale alpha0 = 1 (entries ~1, not ~1e8)
    alpha = 1.0
    # not the tip (lambda = lambda_max, a single point: tau -> +inf) and not lambda -> 0 (tau -> -inf):
    # where the best tau is unbounded, Clarabel stops at a finite one that meets its tolerances, and
    # its t is off (0.6 % low here with lambda down to 1e-6 lambda_max; at alpha = 40, with entries of
    # 1e8, twice the exact margin); the tuner never relies on it: it certifies by ``dense_check``
    points = [pt for pt in _grid(chain, 6, lam_lo=1e-3) if pt[1] < 1.0]
    sol = _Solver(chain, alpha, points, lambda_max(P))
    cap = 1e6  # above every margin: the smallest margin binds
    taus, t = sol.step_multipliers(P, L, t_cap=cap)
    exact = min(
        float(slice_margins(chain, P, L, alpha, piece, np.array([lam]), np.array([gam]))[0])
        for piece, lam, gam in sol.points
    )
    assert t == pytest.approx(exact, rel=1e-6)
    n = len(sol.points)
    sparse_, dense = LmiProblem(n + 1), LmiProblem(n + 1)
    for j, (piece, lam, gam) in enumerate(sol.points):
        M, N = slice_matrices(chain, P, L, alpha, piece, lam, gam)
        sparse_.nsd(M, np.array([N, P]), at=[j, n])
        F = np.zeros((n + 1, chain.m, chain.m))
        F[j], F[-1] = N, P
        dense.nsd(M, F)
    for prob in (sparse_, dense):
        prob.le(np.eye(n + 1)[-1], cap)
    A_s, b_s, _ = sparse_._constraints()
    A_d, b_d, _ = dense._constraints()
    assert (A_s != A_d).nnz == 0 and np.array_equal(b_s, b_d)
    x_s, x_d = sparse_.solve(-np.eye(n + 1)[-1]), dense.solve(-np.eye(n + 1)[-1])
    assert np.array_equal(x_s[0], x_d[0]) and x_s[0][-1] == pytest.approx(exact, rel=1e-6)
    with pytest.raises(ValueError, match="2 coefficient matrices for 1 variables"):
        sparse_.nsd(M, np.array([N, P]), at=[0])


def test_the_tuner_without_its_solver_names_the_extra_to_install(tmp_path):
    """Clarabel is the ``tune`` extra: where it cannot be imported, ``ftq-tune`` stops before any work
    with exit 1, says what to install, and writes nothing."""
    import subprocess
    import sys

    out = tmp_path / "gains.json"
    code = (
        "import sys; sys.modules['clarabel'] = None\n"  # what an install without the extra sees
        "from ftq_fmu.tuning.cli import main\n"
        f"sys.exit(main(['--m', '2', '--alpha', '40', '--json', {str(out)!r}]))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert 'pip install "ftq-fmu[tune]"' in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists() and not list(tmp_path.iterdir())
