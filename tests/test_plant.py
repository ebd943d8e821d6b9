"""Eq. (1): the rigid body, its RK4 stepping and the measured output."""

import math

import numpy as np
import pytest

from ftq_fmu.core.params import QuadrotorParams
from ftq_fmu.core.plant import Plant, rigid_body_rhs


def test_hover_is_an_equilibrium():
    p = Plant()
    for _ in range(100):
        p.step([p.params.hover_thrust, 0, 0, 0], [0] * 6, 1e-2)
    assert np.allclose(p.x, 0.0, atol=1e-14)


def test_free_fall_matches_kinematics():
    p = Plant()
    for _ in range(100):
        p.step([0, 0, 0, 0], [0] * 6, 1e-2)
    assert p.x[2] == pytest.approx(0.5 * 9.81 * 1.0**2, rel=1e-12)  # z down
    assert p.x[8] == pytest.approx(9.81, rel=1e-12)


def test_rotation_matrix_convention():
    """Tilted by theta with thrust m g: horizontal acceleration -g tan... from R e3 (docs/EQUATIONS.md, section 1)."""
    prm = QuadrotorParams()
    th = 0.3
    dx = rigid_body_rhs([0, 0, 0, 0, th, 0, 0, 0, 0, 0, 0, 0], [prm.m * prm.g, 0, 0, 0], [0] * 6, prm)
    assert dx[6] == pytest.approx(-prm.g * math.sin(th))  # nose-up pitch accelerates towards -X
    assert dx[8] == pytest.approx(prm.g * (1 - math.cos(th)))


def test_torque_free_rotation_conserves_angular_momentum():
    prm = QuadrotorParams(Ix=1.0, Iy=2.0, Iz=3.0)
    p = Plant(prm, x0=[0, 0, 0, 0, 0, 0, 0, 0, 0, 0.3, 0.2, 0.1], substeps=4)
    J = np.array([1.0, 2.0, 3.0])
    h0 = np.linalg.norm(J * p.x[9:]) ** 2
    e0 = np.sum(J * np.array(p.x[9:]) ** 2)
    for _ in range(200):
        p.step([0, 0, 0, 0], [0] * 6, 1e-2)
    assert np.linalg.norm(J * p.x[9:]) ** 2 == pytest.approx(h0, rel=1e-9)
    assert np.sum(J * np.array(p.x[9:]) ** 2) == pytest.approx(e0, rel=1e-9)


def test_rk4_is_fourth_order():
    def run(sub):
        p = Plant(x0=[0, 0, 0, 0, 0.1, -0.1, 0, 0, 0, 0.5, -0.3, 0.2], substeps=sub)
        p.step([15.0, 1.0, -1.0, 0.5], [0.1, 0, 0, 0, 0, 0.01], 0.5)
        return np.array(p.x)

    ref = run(256)
    e1, e2 = np.linalg.norm(run(4) - ref), np.linalg.norm(run(8) - ref)
    assert 12 < e1 / e2 < 20  # 2^4 = 16


def test_disturbances_enter_as_forces_and_moments():
    prm = QuadrotorParams()
    dx = rigid_body_rhs([0] * 12, [prm.m * prm.g, 0, 0, 0], [2.0, -4.0, 6.0, 1.2416, 0, 0], prm)
    assert dx[6:9] == pytest.approx([1.0, -2.0, 3.0])
    assert dx[9] == pytest.approx(1.0)


def test_noise_is_bounded_and_reproducible():
    def outputs(seed):
        p = Plant(noise_amplitude=1e-3, noise_seed=seed)
        ys = []
        for _ in range(500):
            p.step([p.params.hover_thrust, 0, 0, 0], [0] * 6, 1e-3)
            ys.append(p.y)
        return np.array(ys)

    a, b, c = outputs(7), outputs(7), outputs(8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.max(np.abs(a)) <= 1e-3 and np.max(np.abs(a)) > 9e-4


@pytest.mark.parametrize("kwargs", [{"substeps": 0}, {"noise_amplitude": -1.0}, {"x0": [0.0] * 5}])
def test_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        Plant(**kwargs)


def test_bad_parameters():
    with pytest.raises(ValueError, match="QuadrotorParams.m"):
        QuadrotorParams(m=-1.0)


@pytest.mark.parametrize("seed", [0, 1, 7, 42, 2**32 - 1, 2**32, 2**64 + 5, 10**30, 2**160 + 3])
def test_noise_draws_are_numpys_bit_for_bit(seed):
    """The plant's numpy-free generator (core/noise.py) draws what numpy.random.default_rng(seed).uniform
    draws, for seeds of one to six 32-bit words (the seed pool's two mixing loops)."""
    from ftq_fmu.core.noise import UniformNoise

    ours, theirs = UniformNoise(seed), np.random.default_rng(seed)
    for amplitude in (1e-3, 0.5, 3.0):
        for _ in range(200):
            assert ours.uniform(-amplitude, amplitude, 4) == theirs.uniform(-amplitude, amplitude, 4).tolist()
    with pytest.raises(ValueError, match="seed must be >= 0"):
        UniformNoise(-1)
