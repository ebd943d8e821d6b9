"""Fixed-time differentiator of Sec. 4.1, eq. (12), one per output channel.

For a chain of m integrators with scalar output y (m = 4 for X, Y, Z and m = 2 for psi):

    dz/dt = A z + B v + G(sigma),   sigma = y - C z,                                   (12)
    G(sigma)_i = 1/2 L_i (|sigma|^(1 - rt_i) + |sigma|^(1 + rt_i)) sign(sigma),
    rt_i = i mu / (1 + (m - 1) mu),

which is the observer convention ``1/2 (D_rt(|sigma|^-1) + D_rt(|sigma|)) L sigma``: sub-linear near
sigma = 0 (finite-time convergence), super-linear far from it (uniform in the initial error).  The
model term B v drives the top derivative with the controller's virtual input v, since after
linearisation y^(m) = b(z) + Delta(z) ubar = v.  With ``linear=True`` the exponents are zero and the
same L gives the linear high-gain observer dz/dt = A z + B v + L sigma.

The settling-time bound for gains certified by the LMIs of Theorem 4.1 is
T_max = 2 (1 + (m - 1) mu) / (alpha mu)  (2.65 s for m = 4, mu = 0.02, alpha = 40).

Sampling (``ChainDifferentiator.step``).  The observer is integrated with ``substeps`` internal
steps of one of ``METHODS`` over each communication step, from the previous sample y_{k-1} to the
current one y_k: the sub-steps see y as the ramp between the two (a first-order hold), and the model
input v held.  One sub-step sees y_k at its end, which is the certified scheme (implicit Euler,
``substeps = 1``) unchanged.  Holding y_k flat over the sub-steps instead (``hold="zero"``) feeds the
high-gain observer a staircase: its sampling ripple reaches the higher estimates (alone on a
smoothstep, a jerk error 200-340 times the signal's peak jerk), and the closed loop, which
reconstructs attitude from them, diverges for 2 or more sub-steps at every step size
(``stability.py`` gives the spectral radius of the loop's one-step map for both holds).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb, copysign, exp, log

from . import snapshot
from .channels import CHANNELS as _CHANNELS
from .channels import GAIN_GROUPS, flattened  # GAIN_GROUPS: the gain signal of each chain order m
from .plant import MEASURED_NAMES, MEASURED_UNITS
from .variables import Table, Variable, family, vector_parameter

METHODS = ("rk4", "implicit_euler")
HOLDS = ("first", "zero")  # how the sub-steps see the measurement between samples (``ChainDifferentiator.step``)
CHANNEL_ORDERS = tuple(c.order for c in _CHANNELS)  # one chain of m = r integrators per output
ESTIMATE_NAMES, ESTIMATE_UNITS = flattened("_hat", -1)


def dot(a, b) -> float:
    """sum_i a_i b_i added left to right.  Not ``sum()``: from Python 3.12 on it compensates the
    rounding of floats, so the same FMU would give other bits in another host Python."""
    acc = 0.0
    for x, y in zip(a, b):
        acc += x * y
    return acc


def settling_time_bound(m: int, mu: float, alpha: float) -> float:
    """T_max = 2 (1 + (m - 1) mu) / (alpha mu) of Theorem 4.1."""
    return 2.0 * (1.0 + (m - 1) * mu) / (alpha * mu)


def homogeneity_exponents(m: int, mu: float) -> tuple[float, ...]:
    """rt_i = i mu / (1 + (m - 1) mu), i = 1..m (Sec. 4.1)."""
    return tuple(i * mu / (1.0 + (m - 1) * mu) for i in range(1, m + 1))


def injection(sigma: float, gains, exponents) -> list[float]:
    """Output injection of eq. (12): entry i is 1/2 L_i (|s|^(1-rt_i) + |s|^(1+rt_i)) sign(s)."""
    a = abs(sigma)
    if a == 0.0:
        return [0.0] * len(gains)
    return [copysign(0.5 * li * (a ** (1.0 - ri) + a ** (1.0 + ri)), sigma) for li, ri in zip(gains, exponents)]


def observer_gains_from_pole(m: int, omega: float) -> tuple[float, ...]:
    """L_i = binom(m, i) omega^i: A - L C has all m eigenvalues at -omega (used at |sigma| = 1)."""
    return tuple(comb(m, i) * omega**i for i in range(1, m + 1))


class ChainDifferentiator:
    """Eq. (12) for one chain of m integrators; ``z`` holds [y, y', ..., y^(m-1)] estimates."""

    def __init__(
        self,
        gains,
        mu: float,
        z0=None,
        method: str = "rk4",
        substeps: int = 1,
        linear: bool = False,
        hold: str = "first",
    ) -> None:
        self.gains = tuple(float(g) for g in gains)
        self.m = len(self.gains)
        if self.m < 1:
            raise ValueError("differentiator needs at least one gain")
        if not all(g > 0 for g in self.gains):
            raise ValueError(f"differentiator gains must be positive, got {self.gains}")
        if not 0.0 < mu < 1.0:
            raise ValueError(f"differentiator mu must lie in (0, 1), got {mu!r}")
        if method not in METHODS:
            raise ValueError(f"differentiator method must be one of {METHODS}, got {method!r}")
        if int(substeps) < 1:
            raise ValueError(f"differentiator substeps must be >= 1, got {substeps!r}")
        if hold not in HOLDS:
            raise ValueError(f"differentiator hold must be one of {HOLDS}, got {hold!r}")
        self.hold = hold
        self.y_prev: float | None = None  # the previous sample (the start of the ramp)
        self.mu = float(mu)
        self.method = method
        self.substeps = int(substeps)
        self.linear = bool(linear)
        self.exponents = (0.0,) * self.m if linear else homogeneity_exponents(self.m, mu)
        self.z = [0.0] * self.m if z0 is None else [float(v) for v in z0]
        if len(self.z) != self.m:
            raise ValueError(f"differentiator initial estimate needs {self.m} entries")
        self._dt: float | None = None  # the sub-step _prepare computed the powers for
        self._ell, self._ell_prev = 0.0, None  # ln of the last two roots (warm start)

    #: what evolves as the chain steps: the estimates, the previous sample, the roots' warm start
    STATE_FIELDS = ("z", "y_prev", "_ell", "_ell_prev")
    #: fields that are None before the first step (``snapshot.conform``)
    OPTIONAL = frozenset({"y_prev", "_ell_prev"})

    def state(self) -> dict:
        """What evolves as the chain steps, as plain data (``snapshot``): ``STATE_FIELDS``.

        The sub-step's powers and coefficients (``_prepare``) are not in it: they follow from the
        gains and the sub-step, and are computed afresh after ``restore`` (the same bits)."""
        return snapshot.capture(self, self.STATE_FIELDS)

    def restore(self, state: dict) -> None:
        """Continue from ``state()``'s data (of a chain with the same parameters); ``ValueError``
        naming the field if it is not such data (nothing is changed then)."""
        s = snapshot.checked(state, self.state(), "ChainDifferentiator", self.OPTIONAL)
        self.z, self.y_prev, self._ell, self._ell_prev = (s[f] for f in self.STATE_FIELDS)
        self._dt = None  # _prepare runs again at the next implicit step

    def rhs(self, z, y: float, v: float) -> list[float]:
        """dz/dt of eq. (12) with y and v held."""
        g = injection(y - z[0], self.gains, self.exponents)
        m = self.m
        return [(z[i + 1] if i + 1 < m else v) + g[i] for i in range(m)]

    def step(self, y: float, v: float, h: float) -> None:
        """Advance the estimate over one communication step h: the sub-steps see y as the ramp from
        the previous sample to ``y`` (first-order hold; flat at ``y`` with ``hold="zero"``), v held."""
        prev, self.y_prev = self.y_prev, y
        n = self.substeps
        if n == 1 and self.method == "implicit_euler":  # the certified configuration: y at the end
            self._implicit_euler(y, v, h)
            return
        start = y if prev is None or self.hold == "zero" else prev
        dt = h / n
        ramp = [y if j == n else start + (y - start) * (j / n) for j in range(n + 1)]  # y at the sub-step ends
        if self.method == "rk4":
            for j in range(n):
                self._rk4(ramp[j], 0.5 * (ramp[j] + ramp[j + 1]), ramp[j + 1], v, dt)
        else:
            for j in range(1, n + 1):
                self._implicit_euler(ramp[j], v, dt)

    def _rk4(self, y0: float, y_mid: float, y1: float, v: float, dt: float) -> None:
        """One classical RK4 step with y at the start, middle and end of the step."""
        z, m, f = self.z, self.m, self.rhs
        k1 = f(z, y0, v)
        k2 = f([z[i] + 0.5 * dt * k1[i] for i in range(m)], y_mid, v)
        k3 = f([z[i] + 0.5 * dt * k2[i] for i in range(m)], y_mid, v)
        k4 = f([z[i] + dt * k3[i] for i in range(m)], y1, v)
        self.z = [z[i] + dt / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]) for i in range(m)]

    def _implicit_euler(self, y: float, v: float, dt: float) -> None:
        """Backward Euler z+ = z + dt (A z+ + B v + G(y - z1+)), solved exactly.

        Back-substituting the chain gives z1+ = c + sum_i dt^i G_i(s) with
        c = sum_j dt^(j-1) z_j + dt^m v and s = y - z1+, so s solves the scalar, strictly increasing
        equation s + sum_i dt^i G_i(s) = y - c.  Its root lies between 0 and w = y - c; it is found by
        Newton iteration in ln |s|, warm-started at the previous step's root (``_root``).  The
        scheme is unconditionally stable for the injection term.
        """
        if dt != self._dt:
            self._prepare(dt)
        z = self.z
        w = y - self._dtm * v - dot(self._dtp, z)
        a = self._root(abs(w))
        # G_i(s) = 1/2 L_i (a^(1 - r_i) + a^(1 + r_i)) sign(s) = 1/2 L_i a (q^i + p^i), p = a^r_1 = 1/q
        if a > 0.0 and not self.linear:
            p = a**self._r1
            q = 1.0 / p
        else:
            p = q = 1.0
        sa = a if w >= 0.0 else -a
        pk, qk = p, q
        g = []
        for hl in self._half_gains:
            g.append(hl * sa * (qk + pk))
            pk *= p
            qk *= q
        new = z[:]
        top = v
        for i in self._backwards:
            top = new[i] = z[i] + dt * (top + g[i])
        self.z = new

    def _prepare(self, dt: float) -> None:
        """Powers of dt and the root's coefficients for a sub-step dt (computed once per dt)."""
        m = self.m
        self._dt = dt
        self._dtp = [dt**j for j in range(m)]
        self._dtm = dt**m
        self._half_gains = [0.5 * g for g in self.gains]
        coeffs = [dt ** (i + 1) * 0.5 * self.gains[i] for i in range(m)]
        self._coeffs = coeffs
        self._den = 1.0 + 2.0 * dot(coeffs, (1.0,) * m)  # the root's slope when every exponent is zero
        self._r1 = self.exponents[0]
        self._rcoef = [ci * ri for ci, ri in zip(coeffs, self.exponents)]
        self._sums = {4: _sums4, 2: _sums2}.get(m, _sums)
        self._backwards = tuple(range(m - 1, -1, -1))

    def _root(self, target: float) -> float:
        """Root a in [0, target] of a + sum_i c_i (a^(1-r_i) + a^(1+r_i)) = target (c_i = dt^i L_i / 2).

        Written a S(a) = target with S(a) = 1 + sum_i c_i (q^i + p^i), p = a^r_1 = 1/q (r_i = i r_1),
        it is solved in l = ln a: G(l) = l + ln S - ln target = 0 with G' = 1 + sum_i c_i r_i (p^i -
        q^i) / S in (1 - r_m, 1 + r_m).  G is nearly linear, so Newton from the previous root
        converges in one or two steps from where the last two roots point; it stops when the step
        is below 1e-8, where the error left is of order r_m 1e-16: double precision.
        """
        if target < 1e-250 or self.linear:  # below any meaningful error, or no exponents: linear root
            return target / self._den
        r1, coeffs, rcoef = self._r1, self._coeffs, self._rcoef
        log_t = log(target)
        # start where the last two roots point (the root moves smoothly), else at the linear root
        ell = 2.0 * self._ell - self._ell_prev if self._ell_prev is not None else log_t - log(self._den)
        sums = self._sums
        for _ in range(50):
            p = exp(r1 * ell)
            S, dS = sums(p, 1.0 / p, coeffs, rcoef)
            step = (ell + log(S) - log_t) / (1.0 + dS / S)
            ell -= step
            if abs(step) <= 1e-8:
                break
        self._ell_prev, self._ell = self._ell, ell
        return exp(ell)


def _sums(p: float, q: float, c, rc) -> tuple[float, float]:
    """S = 1 + sum_i c_i (q^i + p^i) and dS = sum_i (c_i r_i) (p^i - q^i), i = 1..m (any m)."""
    S, dS, pk, qk = 1.0, 0.0, p, q
    for ci, rci in zip(c, rc):
        S += ci * (qk + pk)
        dS += rci * (pk - qk)
        pk *= p
        qk *= q
    return S, dS


def _sums4(p: float, q: float, c, rc) -> tuple[float, float]:
    """``_sums`` for m = 4, unrolled."""
    p2, q2 = p * p, q * q
    p3, q3, p4, q4 = p2 * p, q2 * q, p2 * p2, q2 * q2
    S = 1.0 + c[0] * (q + p) + c[1] * (q2 + p2) + c[2] * (q3 + p3) + c[3] * (q4 + p4)
    dS = rc[0] * (p - q) + rc[1] * (p2 - q2) + rc[2] * (p3 - q3) + rc[3] * (p4 - q4)
    return S, dS


def _sums2(p: float, q: float, c, rc) -> tuple[float, float]:
    """``_sums`` for m = 2, unrolled."""
    p2, q2 = p * p, q * q
    return 1.0 + c[0] * (q + p) + c[1] * (q2 + p2), rc[0] * (p - q) + rc[1] * (p2 - q2)


@dataclass(frozen=True)
class DifferentiatorGains:
    """Gains of the four channel differentiators: L4 for X, Y, Z (m = 4), L2 for psi (m = 2).

    ``alpha`` is the parameter of Theorem 4.1 the gains were tuned for; it only sets T_max.
    The default gains are pole placement at |sigma| = 1 with all poles at -12 rad/s, chosen so that
    the error from the paper's initial differentiation errors falls below 1e-4 before T_max
    (tests/test_differentiator.py); the LMI tuner replaces them with certified gains.
    """

    L4: tuple[float, ...] = observer_gains_from_pole(4, 12.0)
    L2: tuple[float, ...] = observer_gains_from_pole(2, 12.0)
    mu: float = 0.02
    alpha: float = 40.0

    @classmethod
    def from_parameters(cls, p: dict) -> DifferentiatorGains:
        """The gains among a differentiator's block parameters (``VARIABLES``)."""
        L4, L2 = (tuple(p[GAIN_GROUPS[m]]) for m in (4, 2))
        return cls(L4, L2, p["mu"], p["alpha"])

    @property
    def t_max(self) -> float:
        """The larger of the channels' T_max (the m = 4 channels)."""
        return max(settling_time_bound(m, self.mu, self.alpha) for m in (len(self.L4), len(self.L2)))


class FixedTimeDifferentiator:
    """Four channel differentiators: X, Y, Z (m = 4) and psi (m = 2); 14 estimates in all.

    ``z`` is ordered as Phi(x) of eq. (4): [X, X', X'', X''', Y.., Z.., psi, psi'].
    """

    def __init__(
        self,
        gains: DifferentiatorGains | None = None,
        z0=None,
        method: str = "rk4",
        substeps: int = 1,
        linear: bool = False,
        hold: str = "first",
    ) -> None:
        self.gains = gains or DifferentiatorGains()
        z0 = [0.0] * 14 if z0 is None else [float(v) for v in z0]
        if len(z0) != 14:
            raise ValueError(f"differentiator initial estimate needs 14 entries, got {len(z0)}")
        offsets = [sum(CHANNEL_ORDERS[:i]) for i in range(len(CHANNEL_ORDERS))]  # (0, 4, 8, 12)
        self.channels = [
            ChainDifferentiator(
                self.gains.L4 if m == 4 else self.gains.L2,
                self.gains.mu,
                z0[o : o + m],
                method,
                substeps,
                linear,
                hold,
            )
            for o, m in zip(offsets, CHANNEL_ORDERS)
        ]

    @classmethod
    def from_parameters(cls, p: dict) -> FixedTimeDifferentiator:
        """The differentiator configured by its block parameters (``VARIABLES``)."""
        gains = DifferentiatorGains.from_parameters(p)
        return cls(gains, [p[n] for n in VARIABLES.group("z0")], p["method"], p["substeps"], p["linear"])

    @property
    def z(self) -> list[float]:
        return [v for ch in self.channels for v in ch.z]

    def state(self) -> dict:
        """What evolves as the differentiator steps, as plain data: its channels' states, in order."""
        return {"channels": [ch.state() for ch in self.channels]}

    def restore(self, state: dict) -> None:
        """Continue from ``state()``'s data (of a differentiator with the same parameters);
        ``ValueError`` naming the field if it is not such data (nothing is changed then)."""
        s = snapshot.checked(state, self.state(), "FixedTimeDifferentiator", ChainDifferentiator.OPTIONAL)
        for ch, cs in zip(self.channels, s["channels"]):
            ch.restore(cs)

    @property
    def t_max(self) -> float:
        return self.gains.t_max

    def step(self, y, v, h: float) -> None:
        """Advance all channels over h; y = measured [X, Y, Z, psi], v = virtual inputs (4)."""
        for ch, yi, vi in zip(self.channels, y, v):
            ch.step(float(yi), float(vi), h)


VIRTUAL_INPUT_NAMES = ("v1", "v2", "v3", "v4")
VIRTUAL_INPUT_UNITS = ("m/s4", "m/s4", "m/s4", "rad/s2")
_DEFAULT = DifferentiatorGains()

#: the differentiator block's variables (FMU ``FtqDifferentiator``): ``y`` and ``v`` in, ``z`` out
VARIABLES = Table(
    "differentiator",
    "Fixed-time differentiator (eq. 12) for X, Y, Z (4 integrators) and psi (2)",
    (
        vector_parameter(GAIN_GROUPS[4], _DEFAULT.L4, "gain L_{i} of the X, Y, Z differentiators"),
        vector_parameter(GAIN_GROUPS[2], _DEFAULT.L2, "gain L_{i} of the psi differentiator"),
        Variable("mu", "parameter", _DEFAULT.mu, "", "homogeneity parameter mu in (0, 1)"),
        Variable("alpha", "parameter", _DEFAULT.alpha, "", "alpha of Theorem 4.1 the gains were tuned for"),
        Variable("substeps", "parameter", 1, "", "integration sub-steps per communication step"),
        Variable("method", "parameter", "rk4", "", "integration scheme: rk4 or implicit_euler"),
        Variable("linear", "parameter", False, "", "linear high-gain observer (exponents zero)"),
        *family([f"{n}0" for n in ESTIMATE_NAMES], "parameter", "z0", ESTIMATE_UNITS, "initial estimate {}"),
        *family(MEASURED_NAMES, "input", "y", MEASURED_UNITS, "measured {}"),
        *family(
            VIRTUAL_INPUT_NAMES, "input", "v", VIRTUAL_INPUT_UNITS, "virtual input {}: model of the top derivative"
        ),
        *family(ESTIMATE_NAMES, "output", "z", ESTIMATE_UNITS, "estimate {}"),
        Variable("T_max", "output", 0.0, "s", "settling-time bound 2(1+(m-1)mu)/(alpha mu)", "t_max"),
    ),
)
