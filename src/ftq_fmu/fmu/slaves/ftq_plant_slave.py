"""FMU adapter: the quadrotor rigid body of eq. (1) (``ftq_fmu.core.plant``)."""

from ftq_fmu.core.plant import VARIABLES, Plant
from ftq_fmu.fmu.slave_base import BlockSlave


class FtqPlant(BlockSlave):
    """Quadrotor plant: commands ``u`` and disturbances ``dist`` in, measured ``y`` and true ``x`` out."""

    variables = VARIABLES
    role = "plant"  # what the project's metrics and figures find it as (``fmu.catalog``)

    def build(self, p):
        self.plant = Plant.from_parameters(p)

    def publish(self):
        self.write("y", self.plant.y)
        self.write("x", self.plant.x)

    def step(self, t, h):
        self.plant.step(self.read("u"), self.read("dist"), h)
        self.publish()
