"""Sec. 3: Phi(x), b(x), Delta(x) of eqs. (4)-(7) against finite differences and a symbolic oracle."""

import math

import numpy as np
import pytest

from ftq_fmu.core.linearization import (
    check_domain,
    control_law,
    det_delta,
    extend_state,
    lie_derivatives,
    outer_loop,
    outer_loop_gains_from_poles,
)
from ftq_fmu.core.params import QuadrotorParams, SingularityError
from ftq_fmu.core.plant import rigid_body_rhs

PARAMS = QuadrotorParams(Ix=1.1, Iy=1.3, Iz=1.7)  # distinct inertias exercise the gyroscopic terms


def random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        x = rng.uniform(-1.0, 1.0, 14)
        x[4:6] = rng.uniform(-1.2, 1.2, 2)  # theta, phi well inside (-pi/2, pi/2)
        x[9] = rng.uniform(2.0, 40.0)  # zeta > 0
        yield list(x)


def extended_rhs(x14, ubar, params):
    """dx/dt of system (3): plant (1) with u1 = zeta, plus zeta' = eta, eta' = ubar1."""
    x12 = [*x14[:9], *x14[11:]]
    dx = rigid_body_rhs(x12, (x14[9], *ubar[1:]), (0.0,) * 6, params)
    return np.array([*dx[:9], x14[10], ubar[0], *dx[9:]])


def test_output_derivatives_match_finite_differences():
    """y^(r) = b + Delta ubar along the flow, and each entry of Phi is the derivative of the one before."""
    rng = np.random.default_rng(1)
    worst_top, worst_chain = 0.0, 0.0
    for x in random_states(120):
        ubar = rng.uniform(-5.0, 5.0, 4)
        phi, b, delta = lie_derivatives(x, PARAMS)
        xdot = extended_rhs(x, ubar, PARAMS)
        eps = 1e-5
        xp, xm = np.array(x) + eps * xdot, np.array(x) - eps * xdot
        dphi = (np.array(lie_derivatives(list(xp), PARAMS)[0]) - np.array(lie_derivatives(list(xm), PARAMS)[0])) / (
            2 * eps
        )
        top = np.array(b) + np.array(delta) @ ubar
        fd_top = dphi[[3, 7, 11, 13]]
        worst_top = max(worst_top, np.max(np.abs(fd_top - top) / (1.0 + np.abs(top))))
        chain = [i for i in range(14) if i not in (3, 7, 11, 13)]
        worst_chain = max(
            worst_chain,
            np.max(np.abs(dphi[chain] - np.array(phi)[[i + 1 for i in chain]]) / (1 + np.abs(dphi[chain]))),
        )
    assert worst_top <= 1e-6, worst_top
    assert worst_chain <= 1e-6, worst_chain


def test_hand_derivation_equals_symbolic_lie_derivatives():
    lie_symbolic = pytest.importorskip("lie_symbolic")
    oracle = lie_symbolic.numeric_oracle()
    for x in random_states(100, seed=2):
        phi, b, delta = lie_derivatives(x, PARAMS)
        sphi, sb, sdelta = oracle(x, *PARAMS.as_tuple())
        np.testing.assert_allclose(phi, np.array(sphi, float), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(b, np.array(sb, float), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(delta, np.array(sdelta, float), rtol=1e-10, atol=1e-12)


def test_det_delta_closed_form():
    for x in random_states(100, seed=3):
        delta = np.array(lie_derivatives(x, PARAMS)[2])
        assert np.linalg.det(delta) == pytest.approx(det_delta(x, PARAMS), rel=1e-10)


def test_control_law_inverts_delta():
    rng = np.random.default_rng(4)
    for x in random_states(100, seed=4):
        _, b, delta = lie_derivatives(x, PARAMS)
        v = rng.uniform(-3, 3, 4)
        ubar = control_law(x, b, v, PARAMS)
        np.testing.assert_allclose(np.array(b) + np.array(delta) @ ubar, v, atol=1e-10)


def test_hover_needs_no_correction():
    p = QuadrotorParams()
    x = extend_state([0.0] * 12, p.hover_thrust, 0.0)
    phi, b, delta = lie_derivatives(x, p)
    assert np.allclose(phi, 0.0) and np.allclose(b, 0.0)
    assert np.linalg.cond(delta) < 20  # "about 10 in hover" (docs/EQUATIONS.md, section 2)


@pytest.mark.parametrize(
    "index,value,quantity",
    [
        (9, 1e-5, "zeta"),
        (9, 0.0, "zeta"),
        (9, -5.0, "zeta"),
        (5, math.pi / 2, "phi"),
        (4, -math.pi / 2, "theta"),
    ],
)
def test_singularities_raise_named_error(index, value, quantity):
    x = extend_state([0.0] * 12, 19.62, 0.0)
    x[index] = value
    with pytest.raises(SingularityError) as info:
        check_domain(x, QuadrotorParams(), 1e-3, 1e-3)
    assert info.value.quantity == quantity
    assert quantity in str(info.value)


def test_outer_loop_gains_from_poles():
    assert outer_loop_gains_from_poles() == (16.0, 32.0, 24.0, 8.0, 4.0, 4.0)
    k = outer_loop_gains_from_poles((-1, -2, -3, -4), (-5, -6))
    # s^4 + 10 s^3 + 35 s^2 + 50 s + 24 and s^2 + 11 s + 30
    assert k == (24.0, 50.0, 35.0, 10.0, 30.0, 11.0)
    with pytest.raises(ValueError):
        outer_loop_gains_from_poles((1, -2, -3, -4))


def test_outer_loop_is_the_restored_law():
    ref = np.arange(18, dtype=float) * 0.1
    phi = np.arange(14, dtype=float) * 0.2
    k = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    v = outer_loop(phi, ref, k)
    e = phi[0:4] - ref[0:4]
    assert v[0] == pytest.approx(ref[4] - 4 * e[3] - 3 * e[2] - 2 * e[1] - 1 * e[0])
    assert v[3] == pytest.approx(ref[17] - 6 * (phi[13] - ref[16]) - 5 * (phi[12] - ref[15]))


def test_gains_from_poles_are_numpys_poly():
    """The controller's numpy-free pole placement (monic_polynomial) equals numpy.poly on real and
    complex-conjugate pole sets, and all poles at -2 give the paper's gains."""
    from ftq_fmu.core.linearization import monic_polynomial, outer_loop_gains_from_poles

    assert outer_loop_gains_from_poles() == (16.0, 32.0, 24.0, 8.0, 4.0, 4.0)
    rng = np.random.default_rng(11)
    for _ in range(200):
        re, im = -rng.uniform(0.1, 10, 3), rng.uniform(0, 5)
        for poles in ([complex(re[0], im), complex(re[0], -im), re[1], re[2]], list(re) + [-1.5]):
            assert [c.real for c in monic_polynomial(poles)] == np.real(np.poly(poles)).tolist()
    with pytest.raises(ValueError, match="left half plane"):
        outer_loop_gains_from_poles((-1.0, -1.0, 0.5, -1.0))
