"""A test FMU that asks to end the simulation (built by tests/conftest.py).

It counts its steps and outputs the time reached; from time ``stop_at`` on, doStep returns False
without logging an error, which pythonfmu reports as fmi2Discard with fmi2Terminated = true: a
terminate request.
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Integer


class FtqStopper(Fmi2Slave):
    description = "Test FMU: asks to terminate at stop_at"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.stop_at = 0.5
        self.steps = 0
        self.t = 0.0
        self.register_variable(
            Real(
                "stop_at",
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description="time of the request",
            )
        )
        self.register_variable(
            Integer(
                "steps", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete, description="steps taken"
            )
        )
        self.register_variable(
            Real(
                "t", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous, description="time reached"
            )
        )

    def do_step(self, current_time, step_size):
        if current_time >= self.stop_at - 1e-12:
            self.log(f"done at t = {current_time}: requesting the end of the simulation", Fmi2Status.ok)
            return False
        self.steps += 1
        self.t = current_time + step_size
        return True
