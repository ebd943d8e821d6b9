"""FMU adapter: the first-order wind gust (``ftq_fmu.core.wind_gust``), the living example of a new block."""

from ftq_fmu.core.wind_gust import VARIABLES, WindGust
from ftq_fmu.fmu.slave_base import BlockSlave


class FtqWindGust(BlockSlave):
    """Wind gust: the force signal ``force`` (Fx, Fy, Fz) for the plant's disturbance inputs."""

    variables = VARIABLES
    role = "wind"

    def build(self, p):
        self.gust = WindGust.from_parameters(p)

    def publish(self):
        self.write("force", self.gust.force)

    def step(self, t, h):
        self.gust.step(t, h)
        self.publish()
