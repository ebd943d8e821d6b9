"""FMU adapter: the fixed-time differentiator of eq. (12) (``ftq_fmu.core.differentiator``)."""

from ftq_fmu.core.differentiator import VARIABLES, FixedTimeDifferentiator
from ftq_fmu.fmu.slave_base import BlockSlave


class FtqDifferentiator(BlockSlave):
    """Four channel differentiators (X, Y, Z: m = 4; psi: m = 2): measured ``y`` and ``v`` in, ``z`` out."""

    variables = VARIABLES
    role = "differentiator"  # what the project's metrics and figures find it as (``fmu.catalog``)

    def build(self, p):
        self.diff = FixedTimeDifferentiator.from_parameters(p)

    def publish(self):
        self.write("z", self.diff.z)
        self.write("t_max", (self.diff.t_max,))

    def step(self, t, h):
        self.diff.step(self.read("y"), self.read("v"), h)
        self.write("z", self.diff.z)
