"""FMU adapter: the hierarchical PID baseline of Sec. 5.1 (``ftq_fmu.core.pid``)."""

from ftq_fmu.core.pid import VARIABLES, PIDController
from ftq_fmu.fmu.slave_base import SampledControllerSlave


class FtqPid(SampledControllerSlave):
    """Hierarchical PID: PD position loop, small-angle attitude planner, PID attitude loop."""

    variables = VARIABLES
    role = "controller"  # what the project's metrics and figures find it as (``fmu.catalog``)

    def build(self, p):
        self.ctrl = PIDController.from_parameters(p)

    def publish(self):
        self.write("u", self.ctrl.u)
        self.write("attitude_cmd", self.ctrl.attitude_cmd)
