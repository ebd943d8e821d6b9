"""FMU adapter: reference trajectories with derivatives to order 4 (``ftq_fmu.core.trajectory``)."""

from ftq_fmu.core.trajectory import VARIABLES, reference_from_parameters
from ftq_fmu.fmu.slave_base import BlockSlave


class FtqReference(BlockSlave):
    """Reference X_d, Y_d, Z_d (with 4 derivatives) and psi_d (with 2) as the output signal ``ref``."""

    variables = VARIABLES
    role = "reference"  # what the project's metrics and figures find it as (``fmu.catalog``)

    def build(self, p):
        self.ref = reference_from_parameters(p)

    def publish_initial(self):
        self.write("ref", self.ref(self.start_time))

    def step(self, t, h):
        self.write("ref", self.ref(self.communication_point(t, h)))
