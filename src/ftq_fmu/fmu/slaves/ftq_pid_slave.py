"""FMU adapter: the hierarchical PID baseline of Sec. 5.1 (``ftq_fmu.core.pid``)."""

from ftq_fmu.core.pid import VARIABLES, PIDController
from ftq_fmu.fmu.slave_base import BlockSlave


class FtqPid(BlockSlave):
    """Hierarchical PID: PD position loop, small-angle attitude planner, PID attitude loop."""

    variables = VARIABLES

    def build(self, p):
        self.pid = PIDController.from_parameters(p)

    def publish(self):
        self.write("u", self.pid.u)
        self.write("attitude_cmd", self.pid.attitude_cmd)

    def publish_initial(self):
        self.pid.compute(self.start_time, self.read("x"), self.read("ref"))
        self.publish()

    def step(self, t, h):
        self.pid.compute(t, self.read("x"), self.read("ref"))
        self.pid.advance(h)
        self.publish()
