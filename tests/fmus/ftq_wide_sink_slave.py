"""A test FMU with 10^5 Real inputs (built by tests/conftest.py; the wide system of
tests/wide_system.py).  Each doStep: ``weighted = sum((i + 1) * u<i>)`` and ``nonzero`` = the number
of inputs that are not 0.  With ``u<i> = i + k`` for every i (each input fed by the right output),
``weighted`` is the largest the values can give in any pairing; it is exact in binary64 (every
partial sum is an integer below 2^53)."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

N = 100_000


class FtqWideSink(Fmi2Slave):
    description = "Test FMU: 10^5 inputs and their weighted sum"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = [0.0] * N
        self.weighted = 0.0
        self.nonzero = 0.0
        for i in range(N):
            self.register_variable(
                Real(
                    f"u{i}",
                    causality=Fmi2Causality.input,
                    variability=Fmi2Variability.continuous,
                    start=0.0,
                    getter=self._get(i),
                    setter=self._set(i),
                )
            )
        for name in ("weighted", "nonzero"):
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))

    def _get(self, i):
        return lambda: self.u[i]

    def _set(self, i):
        def set_(value):
            self.u[i] = value

        return set_

    def set_real(self, vrs, values):  # value references 0 .. N-1 are the inputs u<i>
        u = self.u
        for vr, value in zip(vrs, values):
            u[vr] = value

    def do_step(self, current_time, step_size):
        total = 0.0
        for i, value in enumerate(self.u):
            total += (i + 1) * value
        self.weighted = total
        self.nonzero = float(sum(1 for value in self.u if value != 0.0))
        return True
