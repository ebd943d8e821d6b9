"""FMU adapter: the feedback-linearising controller with state reconstruction (``ftq_fmu.core.controller``)."""

from ftqcore_controller._slave_base import AdapterSlave
from ftqcore_controller.controller import FLController, FLGains
from ftqcore_controller.differentiator import ESTIMATE_NAMES, ESTIMATE_UNITS
from ftqcore_controller.params import PARAMETER_INFO, QuadrotorParams
from ftqcore_controller.plant import STATE_NAMES, STATE_UNITS
from ftqcore_controller.reconstruction import RECONSTRUCTED_NAMES
from ftqcore_controller.trajectory import REFERENCE_NAMES, REFERENCE_UNITS


class FtqController(AdapterSlave):
    """Dynamic feedback linearisation (eq. 7), outer loop (Sec. 4.3), reconstruction (Sec. 4.2)."""

    description = "Feedback-linearising quadrotor controller with dynamic extension zeta, eta"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.model_parameters(PARAMETER_INFO, QuadrotorParams().as_tuple())
        for i, k in enumerate(FLGains().K, 1):
            self.parameter(f"K[{i}]", k, "", f"outer-loop gain K{i} (Sec. 4.3)")
        self.parameter("mode", "estimated", "", "estimated: use X_hat..; true: use the plant state X..r", "String")
        self.parameter("hold_until", 2.65, "s", "hover hold (ubar = 0, v = 0) while time < hold_until")
        self.parameter("zeta0", 0.0, "N", "initial thrust state zeta; 0 means hover thrust m g")
        self.parameter("eta0", 0.0, "N/s", "initial eta = d zeta / dt")
        self.parameter("zeta_min", 1e-3, "N", "singularity guard: zeta <= zeta_min stops the run")
        self.z_vr = [
            self.input(n, 0.0, u, f"estimate {n} (estimated mode)") for n, u in zip(ESTIMATE_NAMES, ESTIMATE_UNITS)
        ]
        self.r_vr = [self.input(n, 0.0, u, f"reference {n}") for n, u in zip(REFERENCE_NAMES, REFERENCE_UNITS)]
        self.x_vr = [
            self.input(n, 0.0, u, f"plant state {n} (true mode only)") for n, u in zip(STATE_NAMES, STATE_UNITS)
        ]
        self.u_vr = [self.output(f"u{i}", "N", f"command u{i}") for i in range(1, 5)]
        self.v_vr = [
            self.output(f"v{i}", u, f"virtual input v{i}")
            for i, u in zip(range(1, 5), ("m/s4", "m/s4", "m/s4", "rad/s2"))
        ]
        self.rec_vr = [
            self.output(f"{n}_hat", u, f"reconstructed {n}")
            for n, u in zip(RECONSTRUCTED_NAMES, ("rad", "rad", "rad/s", "rad/s", "rad/s"))
        ]
        self.ext_vr = [
            self.output("zeta", "N", "dynamic extension zeta (= u1)"),
            self.output("eta", "N/s", "dynamic extension eta"),
        ]
        self.hold_vr = self.output("holding", "", "1 while the hover hold is active")
        self.ctrl = None

    def build(self):
        params = QuadrotorParams(*self.model_values())
        zeta0 = self.value("zeta0")
        self.ctrl = FLController(
            params,
            FLGains(tuple(self.value(f"K[{i}]") for i in range(1, 7))),
            self.value("mode"),
            self.value("hold_until"),
            zeta0 if zeta0 != 0.0 else None,
            self.value("eta0"),
            self.value("zeta_min"),
        )
        self.meas_vr = self.x_vr if self.ctrl.mode == "true" else self.z_vr

    def _publish(self):
        c = self.ctrl
        self.write(self.u_vr, c.u)
        self.write(self.v_vr, c.v)
        self.write(self.rec_vr, c.recon)
        self.write(self.ext_vr, (c.zeta, c.eta))
        self._x[self.hold_vr] = 1.0 if c.holding else 0.0

    def publish_initial(self):
        self.ctrl.compute(self.start_time, self.values(self.meas_vr), self.values(self.r_vr))
        self._publish()

    def step(self, t, h):
        self.ctrl.compute(t, self.values(self.meas_vr), self.values(self.r_vr))
        self.ctrl.advance(h)
        self._publish()
