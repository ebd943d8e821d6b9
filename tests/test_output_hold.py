"""The FL controller's output-based hold (``hold_mode = "pd"``, Sec. 4.1's remark on [0, T_max]).

Truths: the dirty derivative against its closed forms (a ramp exactly, a sine's steady state); the
PD's first command against the small-angle formulas by hand; the closed loop of the core on small
offsets against a linear small-angle model of the cascade integrated separately; the default mode
against today's law; the FMUs (``system.ssp`` and ``system_output_hold.ssp``) from the claims' offsets.
"""

import math

import numpy as np
import pytest

from ftq_fmu.core.controller import FLController
from ftq_fmu.core.output_hold import DirtyDerivative, OutputHold
from ftq_fmu.core.params import QuadrotorParams
from ftq_fmu.core.pid import pole_matched_gains
from ftq_fmu.core.plant import Plant

H = 1e-3
REF0 = [0.0] * 18  # hover at the origin, psi_d = 0
P = QuadrotorParams()
G = pole_matched_gains()
#: the hand-over's bound on the jump of u1 [N]: zeta takes the applied thrust, so u1 moves by one step
#: of its own slope only (about 3e-4 N in the FMU run); resetting zeta to m g would jump by ~0.2 N
HANDOVER_JUMP = 1e-3


def test_dirty_derivative_of_a_ramp_is_its_closed_form():
    tau, a = 0.02, 3.0
    f = DirtyDerivative(tau, 1)
    beta = (2 * tau - H) / (2 * tau + H)
    for k in range(200):
        d = f.rate(k * H, [a * k * H])[0]
        assert d == pytest.approx(a * (1 - beta**k), abs=1e-12)
        assert f.rate(k * H, [a * k * H])[0] == d  # asking again at the same instant changes nothing
        f.commit()


def test_dirty_derivative_of_a_sine_is_the_filtered_derivative():
    tau, w = 0.02, 5.0
    f = DirtyDerivative(tau, 1)
    ts = np.arange(0, 3.0, H)
    out = []
    for t in ts:
        out.append(f.rate(t, [math.sin(w * t)])[0])
        f.commit()
    # steady state of s / (tau s + 1) on sin(w t): w / sqrt(1 + (w tau)^2) cos(w t - atan(w tau))
    truth = w / math.hypot(1, w * tau) * np.cos(w * ts - math.atan(w * tau))
    late = ts > 1.0
    assert np.max(np.abs(np.array(out)[late] - truth[late])) < 1e-3 * w
    # and it is the derivative, lagged by about tau: central differences of the samples
    fd = np.gradient(np.sin(w * ts), H)
    assert np.max(np.abs(np.array(out)[late] - fd[late])) < 1.5 * w * w * tau


def test_first_command_is_the_small_angle_pd():
    e = {"X": 0.01, "Y": -0.02, "Z": 0.03, "psi": 0.02}
    hold = OutputHold(P)
    u = hold.compute(0.0, [e["X"], e["Y"], e["Z"], e["psi"]], REF0)
    # at rest (rates 0): a = -kp e; theta_d = -(a_x C psi + a_y S psi) / g, phi_d = -(a_x S psi - a_y C psi) / g
    ax, ay, az = (-G["kp_xy"] * e["X"], -G["kp_xy"] * e["Y"], -G["kp_z"] * e["Z"])
    c, s = math.cos(e["psi"]), math.sin(e["psi"])
    th_d, ph_d = -(ax * c + ay * s) / P.g, -(ax * s - ay * c) / P.g
    assert u[0] == pytest.approx(P.m * (P.g - az), rel=1e-12)
    assert u[1] == pytest.approx(P.Ix / P.d * G["kp_att"] * ph_d, rel=1e-12)
    assert u[2] == pytest.approx(P.Iy / P.d * G["kp_att"] * th_d, rel=1e-12)
    assert u[3] == pytest.approx(P.Iz / P.d * G["kp_yaw"] * (-e["psi"]), rel=1e-12)


def closed_loop(ctrl, x0, seconds):
    """The core controller on the core plant, Gauss-Seidel (u_k applied over [t_k, t_k+1]): t, x, u."""
    plant = Plant(P, x0)
    ts, xs, us = [], [], []
    for k in range(round(seconds / H)):
        t = k * H
        ctrl.y_meas = list(plant.y)
        ctrl.compute(t, plant.x, REF0)
        u = list(ctrl.u)
        ctrl.advance(H)
        plant.step(u, [0.0] * 6, H)
        ts.append(t), xs.append(list(plant.x)), us.append(list(ctrl.u))
    return np.array(ts) + H, np.array(xs), np.array(us)


def linear_cascade(x0, z0, seconds, tau=0.02):
    """The small-angle linear model of the PD hold, integrated on its own (RK4, h/10): X with the pitch
    PID under it, Z, each with the continuous dirty derivative w' = (y - w) / tau, rate (y - w) / tau."""

    def rhs(s):
        X, V, th, q, i, wx, Z, Vz, wz = s
        ax = -G["kd_xy"] * (X - wx) / tau - G["kp_xy"] * X
        e = -ax / P.g - th
        az = -G["kd_z"] * (Z - wz) / tau - G["kp_z"] * Z
        dq = G["kp_att"] * e + G["ki_att"] * i - G["kd_att"] * q
        return np.array([V, -P.g * th, q, dq, e, (X - wx) / tau, Vz, az, (Z - wz) / tau])

    s = np.array([x0, 0, 0, 0, 0, x0, z0, 0, z0], float)
    dt, out = H / 10, []
    for k in range(round(seconds / dt)):
        k1 = rhs(s)
        k2 = rhs(s + dt / 2 * k1)
        k3 = rhs(s + dt / 2 * k2)
        k4 = rhs(s + dt * k3)
        s = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if (k + 1) % 10 == 0:
            out.append((s[0], s[6]))
    return np.array(out)


def test_pd_hold_follows_the_small_angle_linear_model():
    x0, z0, T = 0.01, 0.01, 4.0
    ctrl = FLController(P, mode="true", hold_until=100.0, hold_mode="pd")
    t, x, _ = closed_loop(ctrl, [x0, 0, z0] + [0.0] * 9, T)
    lin = linear_cascade(x0, z0, T)
    assert np.max(np.abs(x[:, 0] - lin[:, 0])) < 0.02 * x0
    assert np.max(np.abs(x[:, 2] - lin[:, 1])) < 0.02 * z0
    assert abs(x[-1, 0]) < 0.05 * x0 and abs(x[-1, 2]) < 0.05 * z0  # and it converges at the poles' pace


def test_open_loop_default_is_todays_law():
    """The default hold (no hold_mode given) and hold_mode "open_loop" give the same u, bit for bit,
    whatever the unconnected measurement inputs read; the hold is u = [m g, 0, 0, 0]."""
    x0 = [0.2, -0.1, 0.1, 0.05] + [0.0] * 8
    a = FLController(P, mode="true", hold_until=0.3)
    b = FLController(P, mode="true", hold_until=0.3, hold_mode="open_loop")
    _, xa, ua = closed_loop(a, x0, 1.0)
    b_y = FLController.compute

    def compute(self, t, meas, ref):  # garbage on the measurement inputs
        self.y_meas = [123.0, -7.0, 5.0, 2.0]
        b_y(self, t, meas, ref)

    b.compute = compute.__get__(b)
    _, xb, ub = closed_loop(b, x0, 1.0)
    assert np.array_equal(ua, ub) and np.array_equal(xa, xb)
    assert np.all(ua[:299] == [P.hover_thrust, 0, 0, 0])


def test_core_handover_keeps_u1():
    ctrl = FLController(P, mode="true", hold_until=1.5, hold_mode="pd")
    t, _, u = closed_loop(ctrl, [0.5, 0.5, 0.5, 0.2] + [0.0] * 8, 2.0)
    k = int(np.argmin(np.abs(t - 1.5)))
    du = np.abs(np.diff(u[:, 0]))
    assert np.max(du[k - 3 : k + 3]) < HANDOVER_JUMP
    assert ctrl.state()["output_hold"]["u1_prev"] is not None
    ctrl.restore(ctrl.state())


@pytest.fixture(scope="module")
def holds():
    """The claims' two runs through the FMUs, to a little past T_max."""
    from ftq_fmu import api, claims
    from ftq_fmu.systems import archive_path

    p = claims.offset_parameters(False)
    return {
        name: api.run(archive_path(system), stop=3.5, parameters=dict(p), variables="all").results
        for name, system in (("open", "system"), ("pd", "system_output_hold"))
    }


def test_fmu_pd_hold_reduces_the_error_at_t_max(holds):
    from ftq_fmu import claims

    err = {}
    for name, ts in holds.items():
        t_end = claims.hold_end(ts)
        assert 2.6 < t_end < 2.7  # the differentiator's T_max = 2.65 s
        err[name] = claims.errors_at(ts, t_end)
    assert err["open"]["position"] > 1.7  # the open-loop hold leaves the offset as it is
    assert err["pd"]["position"] < 0.25 * err["open"]["position"]
    assert err["pd"]["psi"] < 0.1 * err["open"]["psi"]


def test_fmu_handover_has_no_jump_in_u1(holds):
    from ftq_fmu import claims

    ts = holds["pd"]
    k = int(np.nonzero(ts.time == claims.hold_end(ts))[0][0])
    du = np.abs(np.diff(ts["controller.u1"]))
    assert np.max(du[k - 3 : k + 3]) < HANDOVER_JUMP
    assert ts["controller.zeta"][k - 1] == ts["controller.u1"][k - 1]  # zeta is the thrust being applied
