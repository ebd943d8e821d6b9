"""The sampled loop with more accurate integration of the differentiator (issue 25, item 1).

The sub-steps of the differentiator see the measurement as the ramp between two samples.  With the
sample held flat over the sub-steps (the scheme before, ``hold="zero"``) the loop diverged with 2 or
more sub-steps; the spectral radius of the loop's one-step map says why, independently of the
simulations: above 1 with the flat sample, below 1 with the ramp.
"""

import numpy as np
import pytest

from ftq_fmu.closed_loop import LoopConfig, simulate
from ftq_fmu.core.differentiator import ChainDifferentiator
from ftq_fmu.stability import SENS_METHODS, SENS_STEPS, SENS_SUBSTEPS, radius_map, spectral_radius
from ftq_fmu.systems import tuned_differentiator

GAINS, METHOD = tuned_differentiator()


def tracking_rms(**kw) -> float:
    cfg = LoopConfig(diff_gains=GAINS, t_end=12.0, hold_until=2.65, **kw)
    try:
        r = simulate(cfg)
    except Exception:  # noqa: BLE001 - a diverged loop stops (singularity); it did not track
        return float("inf")
    e = r["plant.X"] - r["reference.X_d"]
    return float(np.sqrt(np.mean(e[r.time > 7.65] ** 2)))


@pytest.mark.parametrize("method,substeps", [("implicit_euler", 2), ("implicit_euler", 4), ("rk4", 1), ("rk4", 4)])
def test_more_accurate_integration_keeps_the_loop_tracking(method, substeps):
    assert tracking_rms(diff_method=method, diff_substeps=substeps) < 2e-4  # 5.8e-5 with the certified scheme
    assert tracking_rms(diff_method=method, diff_substeps=substeps, diff_hold="zero") > 1e-2  # the defect


def test_one_implicit_substep_is_the_certified_scheme_whatever_the_hold():
    a = simulate(LoopConfig(diff_gains=GAINS, diff_method=METHOD, t_end=4.0, hold_until=2.65))
    b = simulate(LoopConfig(diff_gains=GAINS, diff_method=METHOD, t_end=4.0, hold_until=2.65, diff_hold="zero"))
    assert np.array_equal(a.data, b.data)


def test_the_substeps_see_the_ramp_between_samples():
    """With a linear observer and y a ramp, n sub-steps of implicit Euler over [t_{k-1}, t_k] equal
    one implicit step of size h/n per sample of a signal sampled n times finer."""
    coarse = ChainDifferentiator((40.0, 400.0), 0.02, method="implicit_euler", substeps=4, linear=True)
    fine = ChainDifferentiator((40.0, 400.0), 0.02, method="implicit_euler", substeps=1, linear=True)
    h = 1e-2
    for k in range(50):
        coarse.step(0.3 * k * h, 0.0, h)
        for j in range(1, 5):
            fine.step(0.3 * ((k - 1) + j / 4) * h if k else 0.0, 0.0, h / 4)
    assert np.allclose(coarse.z, fine.z, rtol=1e-12, atol=1e-15)


def test_the_spectral_radius_separates_the_holds():
    flat = radius_map(GAINS, SENS_STEPS, SENS_SUBSTEPS, SENS_METHODS, hold="zero", points=("hover",))
    ramp = radius_map(GAINS, SENS_STEPS, SENS_SUBSTEPS, SENS_METHODS, hold="first", points=("hover",))
    assert max(r for (r,) in ramp.values()) < 1.0  # every cell of the sensitivity grid
    for (method, n, h), (r,) in flat.items():
        if h >= 1e-3 and (n > 1 or method == "rk4"):  # the cells that diverged
            assert r > 1.0, (method, n, h, r)
        if method == "implicit_euler" and n == 1:
            assert r == ramp[(method, n, h)][0] < 1.0


def test_the_radius_at_the_tracking_point_is_below_one():
    cfg = LoopConfig(diff_gains=GAINS, diff_method="implicit_euler", diff_substeps=2)
    assert 0.99 < spectral_radius(cfg, "tracking") < 1.0
    # an outer loop with all poles at -2 rad/s: the slowest mode decays like exp(-2 h) at most
    assert spectral_radius(cfg, "hover") > np.exp(-2.0 * 1e-3) - 1e-3
