"""A test FMU with inputs and outputs of every FMI 2.0 type (built by tests/conftest.py).

Each doStep(t, h): ``count += inc``; ``x += h * u``; ``odd = count is odd`` (or ``flag``, when
``flag`` is set); ``label = f"{tag}{count}"``; ``mode`` (an Enumeration in FMI terms, an Integer
here) = count % 3.  Outputs are computed in doStep only (no direct feedthrough).
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.variables import Boolean, Integer, String

C, V = Fmi2Causality, Fmi2Variability
#: (type, name, causality, variability, description)
VARIABLES = (
    (Real, "u", C.input, V.continuous, "integrated into x"),
    (Integer, "inc", C.input, V.discrete, "added to count every step"),
    (Boolean, "flag", C.input, V.discrete, "forces odd"),
    (String, "tag", C.input, V.discrete, "prefix of label"),
    (Real, "gain", C.parameter, V.fixed, "x' = gain u"),
    (Real, "x", C.output, V.continuous, "integral of gain u"),
    (Integer, "count", C.output, V.discrete, "sum of inc"),
    (Boolean, "odd", C.output, V.discrete, "count is odd, or flag"),
    (String, "label", C.output, V.discrete, "tag followed by count"),
    (Integer, "mode", C.output, V.discrete, "count % 3"),
)


class FtqTypes(Fmi2Slave):
    description = "Test FMU: every FMI 2.0 type in and out"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.inc, self.flag, self.tag = 0.0, 1, False, "n="
        self.x, self.count, self.odd, self.label, self.mode = 0.0, 0, False, "n=0", 0
        self.gain = 1.0
        for type_, name, causality, variability, description in VARIABLES:
            self.register_variable(type_(name, causality=causality, variability=variability, description=description))

    def do_step(self, current_time, step_size):
        self.count += int(self.inc)
        self.x += step_size * self.gain * self.u
        self.odd = bool(self.flag) or self.count % 2 == 1
        self.label = f"{self.tag}{self.count}"
        self.mode = self.count % 3
        return True
