"""A test FMU with inputs and outputs of every FMI 2.0 type (built by tests/conftest.py).

Each doStep(t, h): ``count += inc``; ``x += h * u``; ``odd = count is odd`` (or ``flag``, when
``flag`` is set); ``label = f"{tag}{count}"``; ``mode`` (an Enumeration in FMI terms, an Integer
here) = count % 3.  Outputs are computed in doStep only (no direct feedthrough).
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.variables import Boolean, Integer, String

IN = {"causality": Fmi2Causality.input, "variability": Fmi2Variability.discrete}
OUT = {"causality": Fmi2Causality.output, "variability": Fmi2Variability.discrete}


class FtqTypes(Fmi2Slave):
    description = "Test FMU: every FMI 2.0 type in and out"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.inc, self.flag, self.tag = 0.0, 1, False, "n="
        self.x, self.count, self.odd, self.label, self.mode = 0.0, 0, False, "n=0", 0
        self.gain = 1.0
        self.register_variable(
            Real(
                "u",
                causality=Fmi2Causality.input,
                variability=Fmi2Variability.continuous,
                description="integrated into x",
            )
        )
        self.register_variable(Integer("inc", description="added to count every step", **IN))
        self.register_variable(Boolean("flag", description="forces odd", **IN))
        self.register_variable(String("tag", description="prefix of label", **IN))
        self.register_variable(
            Real(
                "gain", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed, description="x' = gain u"
            )
        )
        self.register_variable(
            Real(
                "x",
                causality=Fmi2Causality.output,
                variability=Fmi2Variability.continuous,
                description="integral of gain u",
            )
        )
        self.register_variable(Integer("count", description="sum of inc", **OUT))
        self.register_variable(Boolean("odd", description="count is odd, or flag", **OUT))
        self.register_variable(String("label", description="tag followed by count", **OUT))
        self.register_variable(Integer("mode", description="count % 3", **OUT))

    def do_step(self, current_time, step_size):
        self.count += int(self.inc)
        self.x += step_size * self.gain * self.u
        self.odd = bool(self.flag) or self.count % 2 == 1
        self.label = f"{self.tag}{self.count}"
        self.mode = self.count % 3
        return True
