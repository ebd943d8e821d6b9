"""A test FMU of FMI 3.0 types and arrays (built with pythonfmu3 by tests/test_fmi3.py).

Each doStep(t, h): ``x += h * u``; ``y[i] = gains[i] * x`` (an array output over an array
parameter); ``count += k``; ``big = 2**40 + count`` (Int64); ``ubig = 2**62 + count`` (UInt64);
``odd = count is odd``; ``label = f"{tag}{count}"``.  From ``stop_at`` on, it asks to end the
simulation (``terminateSimulation``).  (pythonfmu3 0.3.4 makes Float64, Int32, Int64, UInt64,
Boolean, String and Enumeration variables; Float32, Int8 ... UInt32 it cannot.)
"""

import numpy as np
from pythonfmu3 import (
    Boolean,
    Dimension,
    Float64,
    Fmi3Causality,
    Fmi3Slave,
    Fmi3StepResult,
    Fmi3Variability,
    Int32,
    Int64,
    String,
    UInt64,
)

C, V = Fmi3Causality, Fmi3Variability


class FtqTypes3(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "Test FMU: FMI 3.0 types and arrays"
        self.time = 0.0
        self.u, self.k, self.tag, self.stop_at = 0.0, 1, "n=", 1e9
        self.gains = np.array([1.0, 2.0, 3.0])
        self.x, self.count, self.big, self.ubig = 0.0, 0, 2**40, 2**62
        self.odd, self.label = False, "n=0"
        self.y = np.zeros(3)
        three = [Dimension(start="3")]
        reg = self.register_variable
        reg(Float64("time", causality=C.independent, variability=V.continuous))
        reg(Float64("u", causality=C.input, variability=V.continuous, start=0.0))
        reg(Int32("k", causality=C.input, variability=V.discrete, start=1))
        reg(String("tag", causality=C.input, variability=V.discrete, start="n="))
        # pythonfmu3 0.3.4's own array setter calls np.reshape(newshape=...), which numpy 2.4 refuses
        set_gains = lambda v: setattr(self, "gains", np.asarray(v, dtype=float))  # noqa: E731
        reg(Float64("gains", causality=C.parameter, variability=V.fixed, start=[1.0, 2.0, 3.0], dimensions=three,
                    setter=set_gains))  # fmt: skip
        reg(Float64("stop_at", causality=C.parameter, variability=V.fixed, start=1e9))
        reg(Float64("x", causality=C.output, variability=V.continuous))
        reg(Float64("y", causality=C.output, variability=V.continuous, dimensions=three))
        reg(Int32("count", causality=C.output, variability=V.discrete))
        reg(Int64("big", causality=C.output, variability=V.discrete))
        reg(UInt64("ubig", causality=C.output, variability=V.discrete))
        reg(Boolean("odd", causality=C.output, variability=V.discrete))
        reg(String("label", causality=C.output, variability=V.discrete))

    def do_step(self, current_time, step_size):
        self.x += step_size * self.u
        self.y = np.asarray(self.gains, dtype=float) * self.x
        self.count += int(self.k)
        self.big = 2**40 + self.count
        self.ubig = 2**62 + self.count
        self.odd = self.count % 2 == 1
        self.label = f"{self.tag}{self.count}"
        if current_time + step_size >= self.stop_at - 1e-12:
            return Fmi3StepResult(terminateSimulation=True)
        return True
