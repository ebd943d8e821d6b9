"""FMU adapter: persistent bounded disturbances (``ftq_fmu.core.disturbance``) for the plant's inputs."""

from ftq_fmu.core.disturbance import VARIABLES, Disturbance
from ftq_fmu.fmu.slave_base import BlockSlave


class FtqDisturbance(BlockSlave):
    """Disturbance: the signal ``dist`` (Fx, Fy, Fz, Mp, Mq, Mr), bias + amplitude sin(2 pi f (t - t_on) + phase)."""

    variables = VARIABLES
    role = "disturbance"

    def build(self, p):
        self.dist = Disturbance.from_parameters(p)

    def publish_initial(self):
        self.dist.start(self.start_time)
        self.publish()

    def publish(self):
        self.write("dist", self.dist.value)

    def step(self, t, h):
        self.dist.step(t, h, self.communication_point(t, h))
        self.publish()
