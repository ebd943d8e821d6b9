"""FMU adapter: the hierarchical PID baseline of Sec. 5.1 (``ftq_fmu.core.pid``)."""

from dataclasses import fields

from ftqcore_pid._slave_base import AdapterSlave
from ftqcore_pid.params import PARAMETER_INFO, QuadrotorParams
from ftqcore_pid.pid import PIDController, PIDGains
from ftqcore_pid.plant import STATE_NAMES, STATE_UNITS
from ftqcore_pid.trajectory import REFERENCE_NAMES, REFERENCE_UNITS


class FtqPid(AdapterSlave):
    """Hierarchical PID: PD position loop, small-angle attitude planner, PID attitude loop."""

    description = "Hierarchical PID baseline (Sec. 5.1); valid for tilt below 20 degrees"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.model_parameters(PARAMETER_INFO, QuadrotorParams().as_tuple())
        self.gain_names = [f.name for f in fields(PIDGains)]
        for f in fields(PIDGains):
            self.parameter(f.name, f.default, "deg" if f.name.endswith("deg") else "", f"PID gain {f.name}")
        self.x_vr = [self.input(n, 0.0, u, f"plant state {n}") for n, u in zip(STATE_NAMES, STATE_UNITS)]
        self.r_vr = [self.input(n, 0.0, u, f"reference {n}") for n, u in zip(REFERENCE_NAMES, REFERENCE_UNITS)]
        self.u_vr = [self.output(f"u{i}", "N", f"command u{i}") for i in range(1, 5)]
        self.att_vr = [self.output("theta_d", "rad", "commanded pitch"), self.output("phi_d", "rad", "commanded roll")]
        self.pid = None

    def build(self):
        params = QuadrotorParams(*self.model_values())
        self.pid = PIDController(params, PIDGains(*(self.value(n) for n in self.gain_names)))

    def _publish(self):
        self.write(self.u_vr, self.pid.u)
        self.write(self.att_vr, self.pid.attitude_cmd)

    def publish_initial(self):
        self.pid.compute(self.start_time, self.values(self.x_vr), self.values(self.r_vr))
        self._publish()

    def step(self, t, h):
        self.pid.compute(t, self.values(self.x_vr), self.values(self.r_vr))
        self.pid.advance(h)
        self._publish()
