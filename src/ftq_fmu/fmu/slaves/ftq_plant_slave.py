"""FMU adapter: the quadrotor rigid body of eq. (1) (``ftq_fmu.core.plant``)."""

from ftqcore_plant._slave_base import AdapterSlave
from ftqcore_plant.params import PARAMETER_INFO, QuadrotorParams
from ftqcore_plant.plant import DISTURBANCE_NAMES, INPUT_NAMES, OUTPUT_NAMES, STATE_NAMES, STATE_UNITS, Plant


class FtqPlant(AdapterSlave):
    """Quadrotor plant: thrust/torque commands and aerodynamic disturbances in, measured and true states out."""

    description = "Quadrotor rigid body (eq. 1 of the paper), RK4 over each communication step"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.model_parameters(PARAMETER_INFO, QuadrotorParams().as_tuple())
        for name, unit in zip(STATE_NAMES, STATE_UNITS):
            self.parameter(f"{name}0", 0.0, unit, f"initial {name}")
        self.parameter("substeps", 1, "", "RK4 sub-steps per communication step", "Integer")
        self.parameter("noise_amplitude", 0.0, "", "bound a of the uniform noise [-a, a] on X_meas..psi_meas")
        self.parameter("noise_seed", 0, "", "seed of the measurement noise", "Integer")
        units = {"u1": "N", "u2": "N", "u3": "N", "u4": "N"}
        descs = ("total thrust", "roll torque / d", "pitch torque / d", "yaw torque / d")
        self.u_vr = [self.input(n, 0.0, units[n], d) for n, d in zip(INPUT_NAMES, descs)]
        self.d_vr = [
            self.input(n, 0.0, "N" if n.startswith("F") else "N.m", f"aerodynamic disturbance {n}")
            for n in DISTURBANCE_NAMES
        ]
        self.y_vr = [
            self.output(f"{n}_meas", u, f"measured {n} (with noise)") for n, u in zip(OUTPUT_NAMES, STATE_UNITS)
        ]
        self.x_vr = [self.output(n, u, f"true state {n}") for n, u in zip(STATE_NAMES, STATE_UNITS)]
        self.plant = None

    def build(self):
        params = QuadrotorParams(*self.model_values())
        x0 = [self.value(f"{n}0") for n in STATE_NAMES]
        self.plant = Plant(params, x0, self.value("substeps"), self.value("noise_amplitude"), self.value("noise_seed"))

    def publish_initial(self):
        self.write(self.y_vr, self.plant.y)
        self.write(self.x_vr, self.plant.x)

    def step(self, t, h):
        self.plant.step(self.values(self.u_vr), self.values(self.d_vr), h)
        self.publish_initial()
