"""The monolithic closed loop (Fig. 3) and the state reconstruction of Sec. 4.2 along it."""

import csv

import numpy as np
import pytest

from ftq_fmu.closed_loop import (
    ClosedLoopError,
    LoopConfig,
    analytic_tracking_error,
    continuous_true_state,
    simulate,
)
from ftq_fmu.core.linearization import extend_state, lie_derivatives
from ftq_fmu.core.params import QuadrotorParams, SingularityError
from ftq_fmu.core.reconstruction import reconstruct
from ftq_fmu.core.trajectory import TRAJECTORIES, hover_reference

X0 = (0.5, -0.5, 0.3, 0.1) + (0.0,) * 8
CHANNELS = (("X", 0.5, 4), ("Y", -0.5, 4), ("Z", 0.3, 4), ("psi", 0.1, 2))


def tracking_error(res, ch):
    return res[f"plant.{ch}"] - res[f"reference.{ch}_d"]


@pytest.fixture(scope="module")
def true_state_run():
    return simulate(LoopConfig(mode="true", x0=X0, t_end=40.0, h=1e-3))


def test_continuous_true_state_loop_is_exactly_linear():
    cfg = LoopConfig(mode="true", x0=X0, t_end=40.0)
    t = np.linspace(0.0, 40.0, 2001)
    t, states = continuous_true_state(cfg, t)
    ref = np.array([cfg.reference(ti) for ti in t])
    for i, (ch, e0, order) in enumerate(CHANNELS):
        col = (0, 5, 10, 15)[i]
        err = states[:, i] - ref[:, col]
        assert np.max(np.abs(err - analytic_tracking_error(t, e0, 2.0, order))) < 1e-8, ch


def test_fixed_step_zoh_loop_is_close_to_linear(true_state_run):
    res = true_state_run
    for ch, e0, order in CHANNELS:
        dev = tracking_error(res, ch) - analytic_tracking_error(res.time, e0, 2.0, order)
        assert np.max(np.abs(dev)) < 5e-4, ch
    assert res.time[-1] == 40.0 and len(res.time) == 40001
    assert np.array_equal(res.time, np.arange(40001) * 1e-3)  # t_k = k h, no drift


def test_reconstruction_is_exact_along_a_trajectory(true_state_run):
    res = true_state_run
    prm = QuadrotorParams()
    names = ["X", "Y", "Z", "psi", "theta", "phi", "Vx", "Vy", "Vz", "p", "q", "r"]
    worst = 0.0
    for k in range(0, len(res.time), 97):
        x12 = [res[f"plant.{n}"][k] for n in names]
        zeta, eta = res["controller.zeta"][k], res["controller.eta"][k]
        z = lie_derivatives(extend_state(x12, zeta, eta), prm)[0]
        rec = reconstruct(z, zeta, eta, prm)
        worst = max(worst, np.max(np.abs(np.array(rec) - np.array([x12[4], x12[5], *x12[9:]]))))
    assert worst < 1e-10
    assert np.max(np.abs(res["plant.theta"])) > 1e-3  # the trajectory really tilts


@pytest.fixture(scope="module")
def estimated_run():
    return simulate(LoopConfig(mode="estimated", t_end=40.0))


@pytest.mark.slow
def test_estimated_state_loop_tracks(estimated_run):
    res = estimated_run
    t_max = LoopConfig().diff_gains.t_max
    late = res.time > t_max + 5.0
    for ch, _, _ in CHANNELS:
        rms = np.sqrt(np.mean(tracking_error(res, ch)[late] ** 2))
        assert rms <= 1e-3, (ch, rms)
    assert np.max(np.abs(res["plant.theta"])) < np.pi / 2
    assert np.max(np.abs(res["plant.phi"])) < np.pi / 2
    # the differentiator started 1 m off on X and Y and 0.1 rad on psi, and converged
    assert res["differentiator.X_hat"][0] - res["plant.X"][0] == 1.0
    assert res["differentiator.psi_hat"][0] - res["plant.psi"][0] == pytest.approx(0.1)
    after = res.time > t_max
    assert np.max(np.abs(res["differentiator.X_hat"] - res["plant.X"])[after]) < 1e-3


def test_pid_baseline_tracks_the_smoothstep():
    res = simulate(LoopConfig(controller="pid", t_end=40.0))
    late = res.time > 10.0
    for ch, _, _ in CHANNELS:
        assert np.sqrt(np.mean(tracking_error(res, ch)[late] ** 2)) <= 1e-2, ch
    assert np.degrees(np.max(np.abs(res["plant.theta"]))) < 20
    assert np.degrees(np.max(np.abs(res["plant.phi"]))) < 20


def test_fl_follows_a_circle():
    res = simulate(
        LoopConfig(
            mode="true",
            reference=TRAJECTORIES["circle"](1.0, 10.0),
            t_end=20.0,
            x0=(1.0,) + (0.0,) * 11,
        )
    )
    late = res.time > 10.0  # it starts at rest on the circle: the velocity error decays first
    assert np.max(np.abs(tracking_error(res, "X")[late])) < 1e-4
    assert np.max(np.abs(tracking_error(res, "Y")[late])) < 1e-4


def test_singularity_stops_cleanly_and_keeps_results():
    # a 40 m climb (z down: Z_d = -40) with poles at -2 asks for more than 1 g downwards: zeta -> 0
    cfg = LoopConfig(mode="true", reference=hover_reference(z=40.0), t_end=10.0)
    with pytest.raises(ClosedLoopError) as info:
        simulate(cfg)
    err = info.value
    assert isinstance(err.__cause__, SingularityError) and err.__cause__.quantity == "zeta"
    part = err.result
    assert 0 < len(part.time) < cfg.n_steps + 1
    assert np.all(np.isfinite(part.data))
    assert "zeta" in str(err) and "t = " in str(err)


def test_csv_output(tmp_path, estimated_run):
    path = estimated_run.to_csv(tmp_path / "run.csv")
    with path.open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0][0] == "time" and "plant.X" in rows[0] and "differentiator.d3X_hat" in rows[0]
    assert len(rows) == len(estimated_run.time) + 1
    assert float(rows[-1][rows[0].index("plant.X")]) == estimated_run["plant.X"][-1]


@pytest.mark.parametrize("h,t_end", [(0.0, 1.0), (-1e-3, 1.0), (0.3, 1.0)])
def test_bad_step_sizes(h, t_end):
    with pytest.raises(ValueError, match="step"):
        simulate(LoopConfig(h=h, t_end=t_end))


def test_the_pid_gains_place_the_poles_the_rule_states():
    """PD loops: double poles at the FL outer loop's -2; roll/pitch PID: a triple pole at -8."""
    from ftq_fmu.core.controller import FLGains
    from ftq_fmu.core.linearization import outer_loop_gains_from_poles
    from ftq_fmu.core.pid import INNER_POLE, OUTER_POLE, PIDGains

    assert FLGains().K == tuple(outer_loop_gains_from_poles((-OUTER_POLE,) * 4, (-OUTER_POLE,) * 2))
    g = PIDGains()
    for kp, kd in ((g.kp_xy, g.kd_xy), (g.kp_z, g.kd_z), (g.kp_yaw, g.kd_yaw)):
        assert np.allclose(np.roots([1.0, kd, kp]), -OUTER_POLE)
    assert np.allclose(np.roots([1.0, g.kd_att, g.kp_att, g.ki_att]), -INNER_POLE, atol=1e-4)
