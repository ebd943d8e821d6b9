"""Persistent bounded disturbances (Remark 2.1, Corollary 4.1): the block, its FMU in the master, the
linear part's L1 bound, and the claim's verdict."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.signal import StateSpace, lsim

from ftq_fmu import claims
from ftq_fmu import disturbance_bound as db
from ftq_fmu.core.disturbance import VARIABLES, Disturbance
from ftq_fmu.core.plant import DISTURBANCE_NAMES

BIAS = (0.2, -0.1, 0.0, 0.0, 0.01, 0.02)
AMP = (0.5, 0.0, 0.3, 0.0, 0.0, 0.01)
FREQ = (0.05, 0.0, 2.0, 0.0, 0.0, 0.1)
PHASE = (0.0, 0.0, 0.7, 0.0, 0.0, -1.0)
T_ON = 1.5


def _formula(t):
    if t < T_ON:
        return [0.0] * 6
    return [b + a * math.sin(2 * math.pi * f * (t - T_ON) + p) for b, a, f, p in zip(BIAS, AMP, FREQ, PHASE)]


def test_the_block_is_its_formula_sampled_exactly():
    d = Disturbance(BIAS, AMP, FREQ, PHASE, T_ON)
    d.start(0.0)
    assert d.value == [0.0] * 6
    h = 0.001
    for k in range(4000):
        d.step(k * h, h, (k + 1) * h)
        assert d.value == pytest.approx(_formula((k + 1) * h), abs=1e-15)
    assert d.bound() == pytest.approx([abs(b) + abs(a) for b, a in zip(BIAS, AMP)])
    assert d.derivative_bound(2) == pytest.approx([(2 * math.pi * f) ** 2 * abs(a) for a, f in zip(AMP, FREQ)])
    t = np.linspace(T_ON, T_ON + 30.0, 200001)
    samples = np.array([d.at(x) for x in t])
    assert np.all(np.max(np.abs(samples), axis=0) <= np.array(d.bound()) + 1e-12)


def test_the_table_defaults_are_no_disturbance():
    p = {v.name: v.default for v in VARIABLES.of("parameter")}
    d = Disturbance.from_parameters(p)
    assert d.at(10.0) == [0.0] * 6 and d.bound() == (0.0,) * 6
    assert VARIABLES.group("dist") == DISTURBANCE_NAMES
    with pytest.raises(ValueError):
        Disturbance(BIAS, AMP, (-1.0, 0, 0, 0, 0, 0), PHASE)


def test_the_fmu_drives_the_plant_in_the_master():
    import ftq_fmu
    from ftq_fmu.systems import archive_path

    params = {"disturbance.t_on": 0.0, "disturbance.bias_Fz": -4.0, "disturbance.amplitude_Mr": 0.1}
    params["disturbance.frequency_Mr"] = 1.0
    res = ftq_fmu.run(archive_path("system_disturbance"), stop=0.2, parameters=params, variables="all").results
    t = res.time
    assert np.allclose(res["disturbance.Fz"], np.where(t >= 0.0, -4.0, 0.0), atol=0)
    assert np.allclose(res["disturbance.Mr"], 0.02 + 0.1 * np.sin(2 * np.pi * t), atol=1e-15)  # the set's bias
    assert np.allclose(res["disturbance.Fx"], 0.2 + 0.5 * np.sin(2 * np.pi * 0.05 * t), atol=1e-15)  # the set's
    # hover hold (u1 = m g) until T_max: -4 N on Z lifts the 2 kg body with 2 m/s^2 (z down), exactly
    # a staircase force held over each step, so Z(t) = -t^2 (the force acts from the first step on)
    assert res["plant.Z"][-1] == pytest.approx(-(t[-1] ** 2), rel=1e-6)


def test_l1_gains_of_simple_chains_against_closed_forms():
    # m = 1: e' = -l e + w, impulse response exp(-l t): L1 = 1 / l
    assert db.l1_gains([5.0])[0, 0] == pytest.approx(0.2, rel=1e-6)
    # m = 2, both poles at -w: input at the top row to e1 is t exp(-w t) (L1 1 / w^2), to e2 is
    # (1 + w t) exp(-w t) (L1 2 / w); from the first row to e1 it is (1 - w t) exp(-w t), of zero
    # integral and a sign change at t = 1 / w: L1 = 2 int_0^(1/w) = 2 / (e w)
    w = 7.0
    g = db.l1_gains([2 * w, w * w])
    assert g[0, 1] == pytest.approx(1 / w**2, rel=1e-6)
    assert g[1, 1] == pytest.approx(2 / w, rel=1e-6)
    assert g[0, 0] == pytest.approx(2 / (math.e * w), rel=1e-6)


def test_l1_gain_is_the_peak_of_the_worst_case_sign_input():
    """The certified m = 4 gains: simulating the linear error system with scipy under the input
    w(t) = sign(h(T - t)) (|w| = 1) reaches the L1 gain at t = T, and no bounded input exceeds it."""
    from ftq_fmu.systems import tuned_differentiator

    gains, _ = tuned_differentiator()
    F = db.error_matrix(gains.L4)
    g = db.l1_gains(gains.L4)
    T = 0.3
    t = np.linspace(0.0, T, 60001)
    for k, j in ((0, 3), (3, 3), (2, 1)):
        B = np.zeros((4, 1))
        B[j, 0] = 1.0
        C = np.zeros((1, 4))
        C[0, k] = 1.0
        sys = StateSpace(F, B, C, np.zeros((1, 1)))
        _, h = sys.impulse(T=t)
        worst = np.sign(h[::-1])
        _, y, _ = lsim(sys, worst, t)
        assert y[-1] == pytest.approx(g[k, j], rel=2e-3)
        rng = np.random.default_rng(k * 4 + j)
        _, y_any, _ = lsim(sys, rng.uniform(-1, 1, len(t)), t)
        assert np.max(np.abs(y_any)) <= g[k, j] * (1 + 1e-6)


class _Results(dict):
    """What a run's results offer the claim: signals by name and ``time``."""

    time: np.ndarray


def _fake_run(t, err, t_max=2.65):
    results = _Results({"differentiator.T_max": np.full_like(t, t_max)})
    results.time = t
    for ch in ("X", "Y", "Z", "psi"):
        results[f"plant.{ch}"] = err(t)
        results[f"reference.{ch}_d"] = np.zeros_like(t)
    return SimpleNamespace(result=SimpleNamespace(results=results), status="ok")


@pytest.mark.parametrize(
    "measured, growing, verdict",
    [(0.5, False, "supported"), (2.0, False, "contradicted"), (0.5, True, "contradicted")],
)
def test_the_verdict_follows_the_numbers(monkeypatch, measured, growing, verdict):
    """Measured above bound + floor, or a tracking error that grows, contradicts; else supported."""

    def errors(ts, name, gains, t_max, mass):
        scale = 0.0 if name == "disturbance_none" else measured
        return {ch: {"measured": [scale] * 2, "bound": [1.0] * 2, "top_input": 1.0} for ch in claims.CH}

    monkeypatch.setattr(claims, "disturbance_errors", errors)
    t = np.linspace(0.0, 40.0, 4001)
    steady = _fake_run(t, lambda t: 1e-3 * np.exp(-t))
    grows = _fake_run(t, lambda t: 1e-3 * t / 40.0)
    res = {"disturbance_none": steady, "disturbance_constant": steady, "disturbance_slow": grows if growing else steady}
    c = claims.disturbance_claim(res)
    assert set(c) == {"claim", "verdict", "numbers", "data"}
    assert c["verdict"].startswith(verdict)
