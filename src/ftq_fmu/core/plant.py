"""Quadrotor rigid body, eq. (1) of the paper, with the conventions of docs/EQUATIONS.md, section 1.

State (12): ``[X, Y, Z, psi, theta, phi, Vx, Vy, Vz, p, q, r]`` in an inertial frame with z down.
Inputs: thrust and torque commands ``u = [u1, u2, u3, u4]`` and the aerodynamic disturbances
``dist = [Fx, Fy, Fz, Mp, Mq, Mr]`` of Remark 2.1.  Measured output ``y = [X, Y, Z, psi]`` with
optional bounded uniform noise (Sec. 3, eq. (2)).
"""

from __future__ import annotations

from math import cos, sin, tan

from . import snapshot
from .channels import CHANNELS, NAMES
from .noise import UniformNoise
from .params import MODEL_PARAMETERS, QuadrotorParams
from .variables import Table, Variable, family

STATE_NAMES = ("X", "Y", "Z", "psi", "theta", "phi", "Vx", "Vy", "Vz", "p", "q", "r")
INPUT_NAMES = ("u1", "u2", "u3", "u4")
DISTURBANCE_NAMES = ("Fx", "Fy", "Fz", "Mp", "Mq", "Mr")
OUTPUT_NAMES = NAMES  # the flat outputs (``channels.CHANNELS``)
STATE_UNITS = ("m", "m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
INPUT_UNITS = ("N", "N", "N", "N")
DISTURBANCE_UNITS = ("N", "N", "N", "N.m", "N.m", "N.m")
#: the measured outputs y of eq. (2), as the plant publishes and the differentiator reads them
MEASURED_NAMES = tuple(f"{n}_meas" for n in OUTPUT_NAMES)
MEASURED_UNITS = tuple(c.unit for c in CHANNELS)

#: the plant block's variables (FMU ``FtqPlant``): signals ``u`` and ``dist`` in, ``y`` and ``x`` out
VARIABLES = Table(
    "plant",
    "Quadrotor rigid body (eq. 1 of the paper), RK4 over each communication step",
    (
        *MODEL_PARAMETERS,
        *family([f"{n}0" for n in STATE_NAMES], "parameter", "x0", STATE_UNITS, "initial {}"),
        Variable("substeps", "parameter", 1, "", "RK4 sub-steps per communication step"),
        Variable("noise_amplitude", "parameter", 0.0, "", "bound a of the uniform noise [-a, a] on X_meas..psi_meas"),
        Variable("noise_seed", "parameter", 0, "", "seed of the measurement noise"),
        *family(INPUT_NAMES, "input", "u", INPUT_UNITS, "command {} (thrust; torques / d)"),
        *family(DISTURBANCE_NAMES, "input", "dist", DISTURBANCE_UNITS, "aerodynamic disturbance {} (Remark 2.1)"),
        *family(MEASURED_NAMES, "output", "y", MEASURED_UNITS, "measured output {} (eq. 2, with noise)"),
        *family(STATE_NAMES, "output", "x", STATE_UNITS, "true state {}"),
    ),
)


def rigid_body_rhs(x, u, dist, params: QuadrotorParams) -> list[float]:
    """Right-hand side of eq. (1).

    dP/dt = V;  m dV/dt = m g e3 - u1 R e3 + [Fx, Fy, Fz];  [psi', theta', phi'] = W omega;
    J domega/dt = -omega x J omega + d [u2, u3, u4] + [Mp, Mq, Mr],
    with R = Rz(psi) Ry(theta) Rx(phi) and W as printed in Sec. 2.
    """
    _, _, _, psi, th, ph, vx, vy, vz, p, q, r = x
    u1, u2, u3, u4 = u
    fx, fy, fz, mp, mq, mr = dist
    m, d, g, ix, iy, iz = params.m, params.d, params.g, params.Ix, params.Iy, params.Iz
    sps, cps = sin(psi), cos(psi)
    sth, cth = sin(th), cos(th)
    sph, cph = sin(ph), cos(ph)
    a = u1 / m
    return [
        vx,
        vy,
        vz,
        (sph * q + cph * r) / cth,
        cph * q - sph * r,
        p + (q * sph + r * cph) * tan(th),
        -a * (cps * sth * cph + sph * sps) + fx / m,
        -a * (sps * sth * cph - cps * sph) + fy / m,
        g - a * cph * cth + fz / m,
        ((iy - iz) * q * r + d * u2 + mp) / ix,
        ((iz - ix) * p * r + d * u3 + mq) / iy,
        ((ix - iy) * p * q + d * u4 + mr) / iz,
    ]


def rk4_step(rhs, x: list[float], h: float, substeps: int, *args) -> list[float]:
    """Advance dx/dt = rhs(x, *args) by h with ``substeps`` classical Runge-Kutta 4 steps."""
    dt = h / substeps
    half, sixth = 0.5 * dt, dt / 6.0
    for _ in range(substeps):
        k1 = rhs(x, *args)
        k2 = rhs([a + half * k for a, k in zip(x, k1)], *args)
        k3 = rhs([a + half * k for a, k in zip(x, k2)], *args)
        k4 = rhs([a + dt * k for a, k in zip(x, k3)], *args)
        x = [a + sixth * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
    return x


class Plant:
    """The quadrotor advanced over communication steps with inputs held constant (ZOH).

    ``noise_amplitude`` a > 0 adds noise drawn uniformly from [-a, a] to each measured output,
    redrawn at every communication point from ``noise.UniformNoise(noise_seed)`` (the draws of
    ``numpy.random.default_rng(noise_seed)``), so a run is reproducible, in every host.
    """

    def __init__(
        self,
        params: QuadrotorParams | None = None,
        x0=None,
        substeps: int = 1,
        noise_amplitude: float = 0.0,
        noise_seed: int = 0,
    ) -> None:
        self.params = params or QuadrotorParams()
        if int(substeps) < 1:
            raise ValueError(f"Plant substeps must be >= 1, got {substeps!r}")
        if not noise_amplitude >= 0:
            raise ValueError(f"Plant noise_amplitude must be >= 0, got {noise_amplitude!r}")
        self.substeps = int(substeps)
        self.noise_amplitude = float(noise_amplitude)
        self._rng = UniformNoise(int(noise_seed))
        x0 = [0.0] * 12 if x0 is None else [float(v) for v in x0]
        if len(x0) != 12:
            raise ValueError(f"Plant initial state needs 12 entries {STATE_NAMES}, got {len(x0)}")
        self.x = x0
        self.y = self._measure()

    @classmethod
    def from_parameters(cls, p: dict) -> Plant:
        """The plant configured by its block parameters (``VARIABLES``)."""
        x0 = [p[n] for n in VARIABLES.group("x0")]
        return cls(QuadrotorParams.from_parameters(p), x0, p["substeps"], p["noise_amplitude"], p["noise_seed"])

    def _measure(self) -> list[float]:
        y = self.x[:4]
        if self.noise_amplitude > 0.0:
            n = self._rng.uniform(-self.noise_amplitude, self.noise_amplitude, 4)
            y = [y[i] + n[i] for i in range(4)]
        return y

    def step(self, u, dist, h: float) -> None:
        """Advance the state by h with u (4) and dist (6) held, then sample the output."""
        self.x = rk4_step(rigid_body_rhs, self.x, h, self.substeps, u, dist, self.params)
        self.y = self._measure()

    def state(self) -> dict:
        """What evolves as the plant steps, as plain data (``snapshot``): the state ``x``, the last
        measurement ``y`` and the noise generator's state ``_rng``."""
        return {"x": list(self.x), "y": list(self.y), "_rng": self._rng.getstate()}

    def restore(self, state: dict) -> None:
        """Continue from ``state()``'s data (of a plant with the same parameters); ``ValueError``
        naming the field if it is not such data (nothing is changed then)."""
        s = snapshot.checked(state, self.state(), "Plant")
        self._rng.setstate(s["_rng"])  # checks its range before anything is set
        self.x, self.y = s["x"], s["y"]
