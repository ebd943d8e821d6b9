"""A deliberately faulty FMU for the reliability tests (built by tests/conftest.py with pythonfmu).

It integrates x' = u and outputs y = x.  From time ``fail_at`` on, doStep misbehaves according to
``fault``: 0 none, 1 return False (fmi2Discard), 2 raise (the C layer reports an error), 3 output NaN.
``fail_in_init`` = true makes exitInitializationMode raise.  With the environment variable
``FTQ_FAULTY_REJECT`` set, the constructor raises, as an FMU that rejects the host's GUID does in
fmi2Instantiate (pythonfmu itself does not check GUIDs).
"""

import math
import os

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean, Integer


class FtqFaulty(Fmi2Slave):
    description = "Deliberately faulty test FMU"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        if os.environ.get("FTQ_FAULTY_REJECT") and kwargs.get("instance_name") != "dummyInstance":
            raise RuntimeError("GUID mismatch: this FMU rejects the instance")
        self.u = 1.0
        self.y = 0.0
        self.fail_at = 1e9
        self.fault = 0
        self.fail_in_init = False
        self.register_variable(
            Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous, description="input")
        )
        self.register_variable(
            Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous, description="output")
        )
        self.register_variable(
            Real(
                "fail_at",
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description="time of the fault",
            )
        )
        self.register_variable(
            Integer(
                "fault",
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description="kind of fault",
            )
        )
        self.register_variable(
            Boolean(
                "fail_in_init",
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description="fail in init",
            )
        )

    def exit_initialization_mode(self):
        if self.fail_in_init:
            raise RuntimeError("deliberate failure in exitInitializationMode")

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_at - 1e-12:
            if self.fault == 1:
                self.log(f"deliberate discard at t = {current_time}", Fmi2Status.error)
                return False
            if self.fault == 2:
                raise RuntimeError(f"deliberate exception at t = {current_time}")
            if self.fault == 3:
                self.y = math.nan
                return True
        self.y += step_size * self.u
        return True
