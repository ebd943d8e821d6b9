"""A test FMU that asks to end the simulation (built by tests/conftest.py).

It counts its steps and outputs the time reached; from time ``stop_at`` on, doStep returns False
without logging an error, which pythonfmu reports as fmi2Discard with fmi2Terminated = true: a
terminate request.
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Integer

C, V = Fmi2Causality, Fmi2Variability
#: (type, name, causality, variability, description)
VARIABLES = (
    (Real, "stop_at", C.parameter, V.fixed, "time of the request"),
    (Integer, "steps", C.output, V.discrete, "steps taken"),
    (Real, "t", C.output, V.continuous, "time reached"),
)


class FtqStopper(Fmi2Slave):
    description = "Test FMU: asks to terminate at stop_at"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.stop_at = 0.5
        self.steps = 0
        self.t = 0.0
        for type_, name, causality, variability, description in VARIABLES:
            self.register_variable(type_(name, causality=causality, variability=variability, description=description))

    def do_step(self, current_time, step_size):
        if current_time >= self.stop_at - 1e-12:
            self.log(f"done at t = {current_time}: requesting the end of the simulation", Fmi2Status.ok)
            return False
        self.steps += 1
        self.t = current_time + step_size
        return True
