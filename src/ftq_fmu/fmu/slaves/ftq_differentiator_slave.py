"""FMU adapter: the fixed-time differentiator of eq. (12) (``ftq_fmu.core.differentiator``)."""

from ftqcore_differentiator._slave_base import AdapterSlave
from ftqcore_differentiator.differentiator import (
    ESTIMATE_NAMES,
    ESTIMATE_UNITS,
    DifferentiatorGains,
    FixedTimeDifferentiator,
)

DEFAULT = DifferentiatorGains()


class FtqDifferentiator(AdapterSlave):
    """Four channel differentiators (X, Y, Z: m = 4; psi: m = 2) estimating outputs and derivatives."""

    description = "Fixed-time differentiator (eq. 12) for X, Y, Z (4 integrators) and psi (2)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for i, v in enumerate(DEFAULT.L4, 1):
            self.parameter(f"L[{i}]", v, "", f"gain L_{i} of the X, Y, Z differentiators")
        for i, v in enumerate(DEFAULT.L2, 1):
            self.parameter(f"L_psi[{i}]", v, "", f"gain L_{i} of the psi differentiator")
        self.parameter("mu", DEFAULT.mu, "", "homogeneity parameter mu in (0, 1)")
        self.parameter("alpha", DEFAULT.alpha, "", "alpha of Theorem 4.1 the gains were tuned for")
        self.parameter("substeps", 1, "", "integration sub-steps per communication step", "Integer")
        self.parameter("method", "rk4", "", "integration scheme: rk4 or implicit_euler", "String")
        self.parameter("linear", False, "", "linear high-gain observer (exponents zero)", "Boolean")
        for n, u in zip(ESTIMATE_NAMES, ESTIMATE_UNITS):
            self.parameter(f"{n}0", 0.0, u, f"initial estimate of {n}")
        self.y_vr = [
            self.input(f"{n}_meas", 0.0, u, f"measured {n}")
            for n, u in zip(("X", "Y", "Z", "psi"), ("m", "m", "m", "rad"))
        ]
        self.v_vr = [
            self.input(f"v{i}", 0.0, u, f"virtual input v{i}: model of the top derivative")
            for i, u in zip(range(1, 5), ("m/s4", "m/s4", "m/s4", "rad/s2"))
        ]
        self.z_vr = [self.output(n, u, f"estimate {n}") for n, u in zip(ESTIMATE_NAMES, ESTIMATE_UNITS)]
        self.tmax_vr = self.output("T_max", "s", "settling-time bound 2(1+(m-1)mu)/(alpha mu)")
        self.diff = None

    def build(self):
        gains = DifferentiatorGains(
            tuple(self.value(f"L[{i}]") for i in range(1, 5)),
            tuple(self.value(f"L_psi[{i}]") for i in range(1, 3)),
            self.value("mu"),
            self.value("alpha"),
        )
        z0 = [self.value(f"{n}0") for n in ESTIMATE_NAMES]
        self.diff = FixedTimeDifferentiator(
            gains, z0, self.value("method"), self.value("substeps"), self.value("linear")
        )

    def publish_initial(self):
        self.write(self.z_vr, self.diff.z)
        self._x[self.tmax_vr] = self.diff.t_max

    def step(self, t, h):
        self.diff.step(self.values(self.y_vr), self.values(self.v_vr), h)
        self.write(self.z_vr, self.diff.z)
