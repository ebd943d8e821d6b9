"""Sec. 5 reference trajectories: values and derivatives to order 4."""

import numpy as np
import pytest

from ftq_fmu.core.trajectory import (
    REFERENCE_NAMES,
    TRAJECTORIES,
    Constant,
    Sinusoid,
    Smoothstep,
    paper_reference,
)


@pytest.mark.parametrize("traj", [Smoothstep(), Smoothstep(-2.0, 3.0, 7.0, 1.0), Sinusoid(0.7, 9.0, 0.3, 0.1)])
def test_derivatives_match_finite_differences(traj):
    eps = 1e-4
    for t in np.linspace(0.3, 29.7, 25):
        s = np.array(traj(t))
        fd = (np.array(traj(t + eps)) - np.array(traj(t - eps))) / (2 * eps)
        np.testing.assert_allclose(fd[:4], s[1:], rtol=1e-6, atol=1e-9)


def test_smoothstep_is_c4_and_held():
    s = Smoothstep()
    assert s(-1.0) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert s(31.0) == (1.0, 0.0, 0.0, 0.0, 0.0)
    assert s(15.0)[0] == pytest.approx(0.5)
    for t in (1e-9, 30 - 1e-9):
        assert np.allclose(s(t)[1:], 0.0, atol=1e-12)
    assert s(30 - 1e-9)[0] == pytest.approx(1.0)


def test_reference_layout():
    r = paper_reference()(10.0)
    assert len(r) == len(REFERENCE_NAMES) == 18
    assert r[0] == r[5] == r[10] == r[15]
    assert set(TRAJECTORIES) >= {"smoothstep", "hover", "circle", "figure_eight"}
    assert Constant(2.0)(5.0) == (2.0, 0, 0, 0, 0)


def test_circle_is_a_circle():
    ref = TRAJECTORIES["circle"](radius=2.0, period=10.0)
    for t in np.linspace(0, 10, 7):
        r = ref(t)
        assert np.hypot(r[0], r[5]) == pytest.approx(2.0)
        assert np.hypot(r[1], r[6]) == pytest.approx(2.0 * 2 * np.pi / 10)
