"""FMU adapter: the feedback-linearising controller with state reconstruction (``ftq_fmu.core.controller``)."""

from ftq_fmu.core.controller import VARIABLES, FLController
from ftq_fmu.fmu.slave_base import SampledControllerSlave


class FtqController(SampledControllerSlave):
    """Dynamic feedback linearisation (eq. 7), outer loop (Sec. 4.3), reconstruction (Sec. 4.2)."""

    variables = VARIABLES
    role = "controller"  # what the project's metrics and figures find it as (``fmu.catalog``)

    def build(self, p):
        self.ctrl = FLController.from_parameters(p)
        self.measured = "x" if self.ctrl.mode == "true" else "z"

    def _compute(self, t):
        self.ctrl.t_max = self.read("t_max")[0]  # the differentiator's bound: the hold follows a retune
        self.ctrl.y_meas = self.read("y")  # the measured outputs, which hold_mode = "pd" holds on
        super()._compute(t)

    def publish(self):
        c = self.ctrl
        self.write("u", c.u)
        self.write("v", c.v)
        self.write("recon", c.recon)
        self.write("extension", (c.zeta, c.eta))
        self.write("holding", (1.0 if c.holding else 0.0,))
