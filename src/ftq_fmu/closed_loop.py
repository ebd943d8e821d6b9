"""The monolithic closed loop of Fig. 3: reference -> differentiator -> controller -> plant.

This is the in-process reference that the co-simulation must reproduce, coupled exactly as a
fixed-step **Jacobi** master couples the FMUs (zero-order hold, time t_k = t0 + k h):

1. At t_k every block publishes its outputs: reference r(t_k); plant y(t_k) and x(t_k);
   differentiator z(t_k); controller u_k, v_k.  The row of t_k is recorded from these.
2. Every block then advances to t_{k+1} with inputs taken only from what was published at t_k:
   the plant integrates with u_k and the disturbance d(t_k); the differentiator with y(t_k), v_k;
   the controller evaluates its law from z(t_k) (or x(t_k)) and r(t_k), integrates zeta, eta, and
   publishes u_{k+1} = [zeta(t_{k+1}), ubar2..4(t_k)] and v_{k+1} = v(t_k).

Hence the one-step delays: the command the plant applies over [t_k, t_{k+1}] was computed from
the measurements of t_{k-1}, and the differentiator's model input v is one step late as well.
At t_0 the controller's outputs come from its inputs at t_0 (the initialisation exchange).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from sspmaster.timeseries import TimeSeries

from .core.controller import VARIABLES as FL_VARIABLES
from .core.controller import FLController, FLGains
from .core.differentiator import ESTIMATE_NAMES, DifferentiatorGains, FixedTimeDifferentiator
from .core.params import QuadrotorParams
from .core.pid import VARIABLES as PID_VARIABLES
from .core.pid import PIDController, PIDGains
from .core.plant import DISTURBANCE_NAMES, OUTPUT_NAMES, STATE_NAMES, Plant
from .core.trajectory import REFERENCE_NAMES, Reference, paper_reference
from .errors import FtqError


@functools.lru_cache(maxsize=1)
def paper_initial_estimate() -> tuple[float, ...]:
    """The differentiator's initial estimates of Sec. 5.2 (errors of 1 m on X and Y, 0 on Z, 0.1 rad
    on psi): from its paper parameter set (``ssp/parameters/differentiator.ssv``, their one home)
    over the block table's zeros."""
    from sspmaster.ssp.reader import read_ssv

    from .core.differentiator import VARIABLES
    from .fmu.catalog import paper_set

    path = paper_set("FtqDifferentiator")
    values = {p.name: p.value for p in read_ssv(path, str(path))}
    return tuple(float(values.get(n, VARIABLES[n].default)) for n in VARIABLES.group("z0"))


@dataclass
class LoopConfig:
    """Everything a monolithic run needs; defaults are the paper's Sec. 5 set-up.

    ``controller``: "fl" or "pid"; ``mode``: "true" (FL sees the plant state) or "estimated"
    (FL sees only the differentiator).  ``hold_until``: end of the controller's hover hold;
    None means T_max of the differentiator in estimated mode and 0 in true-state mode.
    """

    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    controller: str = "fl"
    mode: str = "estimated"
    t_start: float = 0.0
    t_end: float = 40.0
    h: float = 1e-3
    x0: tuple = (0.0,) * 12
    z0: tuple = field(default_factory=paper_initial_estimate)
    reference: Reference = field(default_factory=paper_reference)
    fl_gains: FLGains = field(default_factory=FLGains)
    pid_gains: PIDGains = field(default_factory=PIDGains)
    diff_gains: DifferentiatorGains = field(default_factory=DifferentiatorGains)
    diff_method: str = "rk4"
    diff_substeps: int = 1
    diff_linear: bool = False
    diff_hold: str = "first"  # "zero": the sub-steps hold the sample flat (the scheme before, for analysis)
    plant_substeps: int = 1
    noise_amplitude: float = 0.0
    noise_seed: int = 0
    hold_until: float | None = None
    zeta0: float | None = None
    eta0: float = 0.0
    disturbance: Callable[[float], tuple] | None = None

    @property
    def n_steps(self) -> int:
        span = self.t_end - self.t_start
        n = round(span / self.h) if self.h > 0 else 0
        if n <= 0 or abs(n * self.h - span) > 1e-9 * max(1.0, self.t_end):
            raise ValueError(f"step h = {self.h} must be positive and divide [{self.t_start}, {self.t_end}]")
        return n


def column_names(cfg: LoopConfig) -> list[str]:
    cols = ["time"]
    cols += [f"reference.{n}" for n in REFERENCE_NAMES]
    cols += [f"plant.{n}" for n in STATE_NAMES]
    cols += [f"plant.{n}_meas" for n in OUTPUT_NAMES]
    if cfg.controller == "fl" and cfg.mode == "estimated":
        cols += [f"differentiator.{n}" for n in ESTIMATE_NAMES]
    if cfg.controller == "fl":  # the FL controller's outputs as its table names them
        signals = ("u", "v", "recon", "extension")
        cols += [f"controller.{n}" for g in signals for n in FL_VARIABLES.group(g)]
    else:
        cols += [f"controller.{n}" for n in PID_VARIABLES.group("u")]
    return cols


LoopResult = TimeSeries  # named time series of a monolithic run


class ClosedLoopError(FtqError):
    """A run stopped early; ``result`` keeps every row up to the last good step."""

    def __init__(self, message: str, result: LoopResult) -> None:
        super().__init__(message)
        self.result = result


def build_blocks(cfg: LoopConfig):
    """Instantiate (plant, differentiator or None, controller); no differentiator in true-state mode."""
    plant = Plant(cfg.params, cfg.x0, cfg.plant_substeps, cfg.noise_amplitude, cfg.noise_seed)
    if cfg.controller == "pid":
        return plant, None, PIDController(cfg.params, cfg.pid_gains)
    if cfg.controller != "fl":
        raise ValueError(f"controller must be 'fl' or 'pid', got {cfg.controller!r}")
    diff = None
    if cfg.mode == "estimated":
        diff = FixedTimeDifferentiator(
            cfg.diff_gains, cfg.z0, cfg.diff_method, cfg.diff_substeps, cfg.diff_linear, cfg.diff_hold
        )
    hold = cfg.hold_until
    if hold is None:
        hold = diff.t_max if diff is not None else 0.0
    ctrl = FLController(cfg.params, cfg.fl_gains, cfg.mode, cfg.t_start + hold, cfg.zeta0, cfg.eta0)
    return plant, diff, ctrl


def loop_step(plant, diff, ctrl, t: float, h: float, ref, dist) -> None:
    """One communication step of the Jacobi-coupled loop from t to t + h (``ref``, ``dist`` at t):
    every block advances from what the others published at t (the plant under the command computed
    at t - h, the differentiator with y(t) and the v of t - h), then the controller computes the
    command of t from the estimates (or the state) of t and integrates its dynamic extension."""
    y = plant.y
    meas = plant.x if diff is None else diff.z
    plant.step(ctrl.u, dist, h)
    if diff is not None:
        diff.step(y, ctrl.v, h)
    ctrl.compute(t, meas, ref)
    ctrl.advance(h)


def simulate(cfg: LoopConfig) -> LoopResult:
    """Run the fixed-step Jacobi-coupled loop; raise ClosedLoopError (with partial results) on failure."""
    n = cfg.n_steps
    h, t0 = cfg.h, cfg.t_start
    plant, diff, ctrl = build_blocks(cfg)
    ref_fn = cfg.reference
    dist_fn = cfg.disturbance
    zero_dist = (0.0,) * len(DISTURBANCE_NAMES)
    cols = column_names(cfg)
    data = np.full((n + 1, len(cols)), np.nan)
    fl = cfg.controller == "fl"
    true_mode = diff is None
    k = 0
    try:
        r = ref_fn(t0)
        ctrl.compute(t0, plant.x if true_mode else diff.z, r)  # initial exchange
        for k in range(n + 1):
            t = t0 + k * h
            r = ref_fn(t)
            u = list(ctrl.u)
            row = [t, *r, *plant.x, *plant.y]
            if not true_mode:
                z = diff.z
                row += z
            if fl:
                v = list(ctrl.v)
                row += [*u, *v, *ctrl.recon, ctrl.zeta, ctrl.eta]
            else:
                row += u
            data[k] = row
            if k == n:
                break
            loop_step(plant, diff, ctrl, t, h, r, dist_fn(t) if dist_fn else zero_dist)
    except Exception as exc:  # keep what was computed
        result = LoopResult(cols, data[: k + 1], exc)
        raise ClosedLoopError(
            f"closed loop stopped at t = {t0 + k * h:.6g} s: {type(exc).__name__}: {exc}", result
        ) from exc
    return LoopResult(cols, data)


def analytic_tracking_error(t, e0: float, lam: float, order: int) -> np.ndarray:
    """Exact error of a linear channel with all poles at -lam and zero initial error derivatives.

    order 4: e0 (1 + lam t + (lam t)^2/2 + (lam t)^3/6) e^{-lam t}; order 2: e0 (1 + lam t) e^{-lam t}.
    """
    s = lam * np.asarray(t, dtype=float)
    poly = sum(s**j / np.prod(range(1, j + 1)) for j in range(order))
    return e0 * poly * np.exp(-s)


def continuous_true_state(cfg: LoopConfig, t_eval, rtol: float = 1e-12, atol: float = 1e-12):
    """Continuous-time FL loop (no sampling, no delay) integrated by scipy's DOP853.

    Returns (t, X14) with X14 the extended state [plant 12 | zeta, eta] -> reordered to the plant's
    12 states followed by zeta, eta.
    """
    from scipy.integrate import solve_ivp

    from .core.linearization import control_law, extend_state, lie_derivatives, outer_loop
    from .core.plant import rigid_body_rhs

    params, K = cfg.params, cfg.fl_gains.K
    zeta0 = params.hover_thrust if cfg.zeta0 is None else cfg.zeta0

    def rhs(t, s):
        x12, zeta, eta = s[:12], s[12], s[13]
        x14 = extend_state(list(x12), zeta, eta)
        phi, b, _ = lie_derivatives(x14, params)
        ub = control_law(x14, b, outer_loop(phi, cfg.reference(t), K), params)
        dx = rigid_body_rhs(x12, (zeta, ub[1], ub[2], ub[3]), (0.0,) * 6, params)
        return [*dx, eta, ub[0]]

    s0 = [*cfg.x0, zeta0, cfg.eta0]
    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), s0, method="DOP853", t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"continuous reference solution failed: {sol.message}")
    return sol.t, sol.y.T
