"""A test FMU with 10^5 Real outputs (built by tests/conftest.py; the wide system of
tests/wide_system.py): after k steps, output ``y<i>`` is ``i + k``."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

N = 100_000


class FtqWideSource(Fmi2Slave):
    description = "Test FMU: 10^5 outputs, y<i> = i + steps taken"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 0
        for i in range(N):
            self.register_variable(
                Real(f"y{i}", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous, getter=self._y(i))
            )

    def _y(self, i):
        return lambda: float(i + self.k)

    def get_real(self, vrs):  # every variable is a Real output: value reference i is y<i>
        k = self.k
        return [float(vr + k) for vr in vrs]

    def do_step(self, current_time, step_size):
        self.k += 1
        return True
