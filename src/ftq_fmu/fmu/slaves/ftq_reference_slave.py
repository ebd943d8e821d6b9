"""FMU adapter: reference trajectories with derivatives to order 4 (``ftq_fmu.core.trajectory``)."""

from ftqcore_reference._slave_base import AdapterSlave
from ftqcore_reference.trajectory import REFERENCE_NAMES, REFERENCE_UNITS, make_reference

CHANNELS = (("X", "m"), ("Y", "m"), ("Z", "m"), ("psi", "rad"))


class FtqReference(AdapterSlave):
    """Reference X_d, Y_d, Z_d (with 4 derivatives) and psi_d (with 2) as outputs."""

    description = "Reference trajectory: smoothstep (paper Sec. 5), hover, circle or figure_eight"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.parameter("trajectory", "smoothstep", "", "smoothstep, hover, circle or figure_eight", "String")
        for ch, unit in CHANNELS:
            self.parameter(f"{ch}_start", 0.0, unit, f"smoothstep start value of {ch}")
        for ch, unit in CHANNELS:
            self.parameter(f"{ch}_end", 1.0, unit, f"smoothstep end value / hover set point of {ch}")
        self.parameter("duration", 30.0, "s", "smoothstep duration")
        self.parameter("t_begin", 0.0, "s", "smoothstep start time")
        self.parameter("radius", 1.0, "m", "circle radius / figure-eight size")
        self.parameter("period", 20.0, "s", "circle / figure-eight period")
        self.r_vr = [self.output(n, u, f"reference {n}") for n, u in zip(REFERENCE_NAMES, REFERENCE_UNITS)]
        self.ref = None

    def build(self):
        self.ref = make_reference(
            self.value("trajectory"),
            [self.value(f"{ch}_start") for ch, _ in CHANNELS],
            [self.value(f"{ch}_end") for ch, _ in CHANNELS],
            self.value("duration"),
            self.value("t_begin"),
            self.value("radius"),
            self.value("period"),
        )

    def publish_initial(self):
        self.write(self.r_vr, self.ref(self.start_time))

    def step(self, t, h):
        # a fixed-step master's next point is t0 + (k + 1) h exactly; t + h can differ in the last bit
        n = (t + h - self.start_time) / h
        k = round(n)
        t_next = self.start_time + k * h if abs(n - k) < 1e-9 else t + h
        self.write(self.r_vr, self.ref(t_next))
