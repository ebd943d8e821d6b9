"""Sec. 4.1: the fixed-time differentiator (12) alone, on known signals."""

import numpy as np
import pytest

from ftq_fmu.core.differentiator import (
    ChainDifferentiator,
    DifferentiatorGains,
    FixedTimeDifferentiator,
    homogeneity_exponents,
    injection,
    settling_time_bound,
)
from ftq_fmu.core.trajectory import Sinusoid, Smoothstep


def test_tmax_of_the_paper():
    assert settling_time_bound(4, 0.02, 40.0) == pytest.approx(2.65)
    assert DifferentiatorGains().t_max == pytest.approx(2.65)
    assert homogeneity_exponents(4, 0.02)[-1] == pytest.approx(0.08 / 1.06)


def test_injection_is_bi_limit_homogeneous():
    L, r = (2.0, 3.0), homogeneity_exponents(2, 0.2)
    g = injection(-4.0, L, r)
    assert g[0] == pytest.approx(-0.5 * 2.0 * (4.0 ** (1 - r[0]) + 4.0 ** (1 + r[0])))
    assert injection(0.0, L, r) == [0.0, 0.0]
    assert injection(1.0, L, r) == pytest.approx(list(L))  # D(1) = I: the linear gain at |sigma| = 1


def run_alone(signal, m, z0_error, method, h, substeps=1, t_end=10.0, linear=False, gains=None):
    default = DifferentiatorGains()
    gains = gains or (default.L4 if m == 4 else default.L2)
    d = ChainDifferentiator(gains, 0.02, None, method, substeps, linear)
    s0 = signal(0.0)
    d.z = [s0[0] + z0_error, *s0[1:m]]
    n = round(t_end / h)
    t = np.arange(n + 1) * h
    err = np.empty(n + 1)
    for k in range(n + 1):
        s = signal(float(t[k]))
        err[k] = max(abs(d.z[i] - s[i]) for i in range(m))
        d.step(s[0], s[m], h)
    return t, err


@pytest.mark.parametrize("method", ["rk4", "implicit_euler"])
@pytest.mark.parametrize("signal", [Smoothstep(0.0, 1.0, 8.0), Sinusoid(0.5, 10.0)])
@pytest.mark.parametrize("m,z0_error", [(4, 1.0), (2, 0.1)])
def test_converges_within_tmax_and_stays(method, signal, m, z0_error):
    """From the paper's initial errors (1 m on X, Y; 0.1 rad on psi) the error is < 1e-4 by T_max.

    h = 0.1 ms: the measurement is held over a step, so the estimate lags by O(h) (next test)."""
    t, err = run_alone(signal, m, z0_error, method, 1e-4, t_end=6.0)
    t_max = settling_time_bound(m, 0.02, 40.0)
    assert err[0] >= z0_error
    assert np.max(err[t >= t_max]) < 1e-4


def test_zero_order_hold_lag_shrinks_with_h():
    sig = Sinusoid(0.5, 10.0)
    errs = [np.max(run_alone(sig, 4, 0.0, "rk4", h, t_end=6.0)[1][round(4.0 / h) :]) for h in (1e-3, 5e-4, 2.5e-4)]
    assert errs[0] > 1e-4  # at the default 1 ms step the lag is visible on this fast signal
    assert errs[0] / errs[1] > 1.8 and errs[1] / errs[2] > 1.8


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_implicit_euler_is_stable_where_rk4_diverges():
    sig = Smoothstep(0.0, 1.0, 8.0)
    big = tuple(v * 5.0 ** (i + 1) for i, v in enumerate(DifferentiatorGains().L4))  # poles at -60
    try:
        _, e_rk4 = run_alone(sig, 4, 1.0, "rk4", 5e-2, t_end=5.0, gains=big)
    except OverflowError:
        e_rk4 = np.array([np.inf])
    _, e_imp = run_alone(sig, 4, 1.0, "implicit_euler", 5e-2, t_end=5.0, gains=big)
    assert not np.all(np.isfinite(e_rk4)) or e_rk4[-1] > 1e3
    assert np.max(e_imp[-20:]) < 0.05  # bounded: only the O(h) lag of a 50 ms step remains


def test_implicit_step_solves_backward_euler_exactly():
    d = ChainDifferentiator((40.0, 600.0, 4000.0, 1e4), 0.02, [0.3, -1.0, 2.0, 5.0], "implicit_euler")
    z, y, v, h = list(d.z), 1.2, 0.7, 0.01
    d.step(y, v, h)
    zn = np.array(d.z)
    residual = zn - np.array(z) - h * np.array(d.rhs(list(zn), y, v))
    assert np.max(np.abs(residual)) < 1e-12


def test_fixed_time_versus_linear_for_large_errors():
    """The bi-limit injection settles large initial errors faster than the linear observer."""
    sig = Smoothstep(0.0, 1.0, 8.0)

    def settle(linear, e0):
        t, err = run_alone(sig, 4, e0, "implicit_euler", 1e-3, linear=linear, t_end=8.0)
        return t[np.nonzero(err > 1e-3)[0][-1]]

    assert settle(False, 1e4) < settle(True, 1e4)


def test_four_channels_layout():
    d = FixedTimeDifferentiator(z0=list(range(14)))
    assert [len(c.z) for c in d.channels] == [4, 4, 4, 2]
    assert d.z == list(map(float, range(14)))
    with pytest.raises(ValueError):
        FixedTimeDifferentiator(z0=[0.0] * 13)
    with pytest.raises(ValueError, match="method"):
        FixedTimeDifferentiator(method="euler")


def _reference_implicit_euler(z, gains, exponents, y, v, dt):
    """The implicit-Euler step as first written (cold-started Newton, one power per term): the
    reference the fast form (warm start, one power per iteration) must reproduce."""
    from math import copysign

    from ftq_fmu.core.differentiator import injection

    m = len(z)
    c = sum(dt**j * z[j] for j in range(m)) + dt**m * v
    w = y - c
    coeffs = [dt ** (i + 1) * 0.5 * gains[i] for i in range(m)]
    target = abs(w)
    if target < 1e-250:
        a = target / (1.0 + 2.0 * sum(coeffs))
    else:
        lo, hi, a = 0.0, target, target / (1.0 + 2.0 * sum(coeffs))
        for _ in range(100):
            phi, dphi = a - target, 1.0
            for ci, ri in zip(coeffs, exponents):
                p1, p2 = a ** (1.0 - ri), a ** (1.0 + ri)
                phi += ci * (p1 + p2)
                dphi += ci * ((1.0 - ri) * p1 + (1.0 + ri) * p2) / a
            hi, lo = (a, lo) if phi > 0.0 else (hi, a)
            nxt = a - phi / dphi
            if abs(nxt - a) <= 4e-16 * a:
                a = nxt
                break
            if not lo < nxt < hi:
                nxt = 0.5 * (lo + hi)
            a = nxt
    g = injection(copysign(a, w), gains, exponents)
    new, top = [0.0] * m, v
    for i in range(m - 1, -1, -1):
        new[i] = z[i] + dt * (top + g[i])
        top = new[i]
    return new


@pytest.mark.parametrize("m", [4, 2, 3])  # 4 and 2: the unrolled power sums; 3: the general ones
def test_fast_implicit_euler_equals_the_reference_scheme(m):
    """Warm start and one power per iteration change nothing beyond 1e-12, relative to each
    estimate's scale (the larger of its value before and after the step: a step whose terms cancel
    has no relative precision of its own), over a converging run with noise and over random states
    spanning 20 decades of error."""
    from ftq_fmu.systems import tuned_differentiator

    gains, _ = tuned_differentiator()
    L = {4: gains.L4, 2: gains.L2}.get(m) or tuple(float(c) * 40.0**i for i, c in enumerate((3, 3, 1), 1))
    ch = ChainDifferentiator(L, gains.mu, [1.0] + [0.0] * (m - 1), "implicit_euler")
    rng = np.random.default_rng(3)
    ref = list(ch.z)
    worst = 0.0
    for k in range(3000):
        y = 1e-3 * rng.uniform(-1, 1) + (0.0 if k < 1500 else np.sin(1e-3 * k))
        v = rng.normal()
        before = list(ref)
        ch.step(y, v, 1e-3)
        ref = _reference_implicit_euler(ref, L, ch.exponents, y, v, 1e-3)
        worst = max(worst, _rel(ch.z, ref, before))
        ch.z = list(ref)  # compare one step at a time, from the same state
    for _ in range(2000):
        z = list(10.0 ** rng.uniform(-12, 8, m) * rng.choice([-1, 1], m))
        y, v = rng.normal() * 10.0 ** rng.uniform(-12, 8), rng.normal()
        ch.z = list(z)
        ch.step(y, v, 1e-3)
        ref = _reference_implicit_euler(z, L, ch.exponents, y, v, 1e-3)
        worst = max(worst, _rel(ch.z, ref, z))
    assert worst <= 1e-12, worst


def _rel(new, ref, before) -> float:
    return max(abs(a - b) / max(abs(b), abs(c), 1e-300) for a, b, c in zip(new, ref, before))


def test_dot_products_add_left_to_right_in_every_python():
    """Not sum(): Python 3.12 compensates float sums (it would give 1.0 here), so FMUs in another host
    Python gave other bits.  Measured: 5 s of the four channels, bit-identical on 3.11, 3.12, 3.13."""
    from ftq_fmu.core.differentiator import dot

    assert dot((1e16, 1.0, -1e16), (1.0, 1.0, 1.0)) == 0.0
    assert dot((0.1, 0.2, 0.3), (1.0, 1.0, 1.0)) == (0.1 + 0.2) + 0.3


def test_a_flat_hold_makes_the_jerk_estimate_follow_the_staircase():
    """The diagnosis of the flat hold (README, docs/EQUATIONS.md): alone on the paper's smoothstep,
    with the certified gains at 1 ms, holding each sample flat over 2 implicit sub-steps or over an
    RK4 step leaves the jerk estimate off by hundreds of times the signal's peak jerk after
    T_max + 5 s, while the certified scheme (one implicit step) and the ramp stay far below it."""
    from ftq_fmu.systems import tuned_differentiator

    gains, _ = tuned_differentiator()
    s, h, n = Smoothstep(), 1e-3, 12_000  # 12 s: the window T_max + 5 s .. 12 s
    peak = max(abs(s(k * h)[3]) for k in range(30_001))

    def jerk_error(method, substeps, hold):
        d = ChainDifferentiator(gains.L4, gains.mu, z0=[0.0] * 4, method=method, substeps=substeps, hold=hold)
        worst = 0.0
        for k in range(1, n + 1):
            d.step(s(k * h)[0], s((k - 1) * h)[4], h)
            if k * h > gains.t_max + 5.0:
                worst = max(worst, abs(d.z[3] - s(k * h)[3]))
        return worst / peak

    assert jerk_error("implicit_euler", 2, "zero") > 100 and jerk_error("rk4", 1, "zero") > 100
    assert jerk_error("implicit_euler", 1, "first") < 0.01 and jerk_error("implicit_euler", 2, "first") < 0.1
