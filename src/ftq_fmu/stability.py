"""Linear stability of the sampled closed loop: the spectral radius of its one-step map.

The Jacobi-coupled loop (``closed_loop.loop_step``, which the co-simulation reproduces to 1e-12)
is a discrete-time system.  Its state at a communication point t_k is

    s_k = [plant x (12) | estimates z (14) | previous samples y_{k-1} (4) | zeta, eta | ubar2..4 | v (4)]

(39 values: the plant's rigid body, the differentiator's chains and the start of the ramp its
sub-steps see, the controller's dynamic extension and the command and model input it published
at t_k, which the plant and the differentiator use over the next step).  ``one_step`` advances
s_k to s_{k+1} exactly as the loop does; ``spectral_radius`` is the largest |eigenvalue| of the
Jacobian of that map, by central differences, at an operating point:

* ``hover`` - the equilibrium at the origin: every estimate exact, zeta = m g, the reference at
  rest (the smoothstep's start, all derivatives zero), the hover hold over;
* ``tracking`` - the state the loop reaches at t = 15 s on the paper's trajectory (mid-move).

The injection of eq. (12) is not differentiable at sigma = 0: its slope grows like |sigma|^(-r),
so a secant Jacobian depends on the size of the perturbation and says nothing about the loop.  The
map is therefore linearised with the injection's tangent at |sigma| = 1, L sigma (the linear
high-gain observer with the same gains, ``diff_linear``), which is the loop's linear part: a radius
below 1 means that small perturbations of it decay, above 1 that they grow.  With the sub-steps
holding the sample flat (``diff_hold="zero"``) the radius exceeds 1 for 2 or more sub-steps at
h >= 1 ms and for RK4, as the simulations diverge; with the ramp between samples (the
differentiator's scheme) it is below 1 in every cell of the sensitivity grid.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .closed_loop import LoopConfig, build_blocks, loop_step
from .core.plant import DISTURBANCE_NAMES

EPS = 1e-7
#: the sensitivity grid (``experiments.sensitivity`` sweeps it through the FMUs)
SENS_STEPS = (0.0005, 0.001, 0.002, 0.004)
SENS_SUBSTEPS = (1, 2, 4)
SENS_METHODS = ("implicit_euler", "rk4")
_ZERO_DIST = (0.0,) * len(DISTURBANCE_NAMES)


def state_of(plant, diff, ctrl) -> np.ndarray:
    """s_k of the blocks (see the module docstring)."""
    prev = [ch.y_prev if ch.y_prev is not None else ch.z[0] for ch in diff.channels]
    return np.array([*plant.x, *diff.z, *prev, ctrl.zeta, ctrl.eta, *ctrl.ubar[1:4], *ctrl.v], dtype=float)


def set_state(plant, diff, ctrl, s) -> None:
    """Put s_k into the blocks (the inverse of ``state_of``)."""
    s = [float(v) for v in s]
    plant.x = s[:12]
    plant.y = plant._measure()
    offset = 12
    for ch in diff.channels:
        ch.z = s[offset : offset + ch.m]
        ch._ell_prev = None  # Newton from the linear root: the map does not depend on the last call
        offset += ch.m
    for i, ch in enumerate(diff.channels):
        ch.y_prev = s[26 + i]
    ctrl.zeta, ctrl.eta = s[30], s[31]
    ctrl.ubar = [0.0, *s[32:35]]
    ctrl.u = [ctrl.zeta, *s[32:35]]
    ctrl.v = s[35:39]


def one_step(cfg: LoopConfig, t: float, s) -> np.ndarray:
    """s_{k+1} from s_k at time t (the reference at t, no disturbance)."""
    plant, diff, ctrl = build_blocks(cfg)
    set_state(plant, diff, ctrl, s)
    loop_step(plant, diff, ctrl, t, cfg.h, cfg.reference(t), _ZERO_DIST)
    return state_of(plant, diff, ctrl)


def jacobian(cfg: LoopConfig, t: float, s, eps: float = EPS) -> np.ndarray:
    s = np.asarray(s, dtype=float)
    cols = []
    for i in range(len(s)):
        d = eps * max(1.0, abs(s[i]))
        up, down = s.copy(), s.copy()
        up[i] += d
        down[i] -= d
        cols.append((one_step(cfg, t, up) - one_step(cfg, t, down)) / (2.0 * d))
    return np.column_stack(cols)


def operating_point(cfg: LoopConfig, which: str) -> tuple[float, np.ndarray]:
    """(t, s) of ``hover`` or ``tracking`` (see the module docstring) for the loop ``cfg``."""
    plant, diff, ctrl = build_blocks(replace(cfg, hold_until=0.0, z0=(0.0,) * 14))
    if which == "hover":
        ctrl.compute(0.0, diff.z, cfg.reference(0.0))
        return 0.0, state_of(plant, diff, ctrl)
    if which != "tracking":
        raise ValueError(f"operating point must be hover or tracking, got {which!r}")
    t_end = 15.0
    ctrl.compute(0.0, diff.z, cfg.reference(0.0))
    n = round(t_end / cfg.h)
    for k in range(n):
        t = k * cfg.h
        loop_step(plant, diff, ctrl, t, cfg.h, cfg.reference(t), _ZERO_DIST)
    return n * cfg.h, state_of(plant, diff, ctrl)


def spectral_radius(cfg: LoopConfig, which: str = "hover") -> float:
    """The largest |eigenvalue| of the one-step map's Jacobian at the operating point ``which``, the
    injection linearised at |sigma| = 1 (see the module docstring)."""
    cfg = replace(cfg, diff_linear=True)
    t, s = operating_point(cfg, which)
    J = jacobian(replace(cfg, hold_until=0.0), t, s)
    if not np.all(np.isfinite(J)):
        return float("inf")
    return float(np.max(np.abs(np.linalg.eigvals(J))))


def radius_map(gains, steps, substeps, methods, hold: str = "first", points=("hover", "tracking")) -> dict:
    """{(method, substeps, h): (radius at each of ``points``)} for the loop with the gains ``gains``;
    inf where the loop leaves its domain before it reaches the point."""
    out = {}
    for method in methods:
        for n in substeps:
            for h in steps:
                cfg = LoopConfig(diff_gains=gains, diff_method=method, diff_substeps=n, diff_hold=hold, h=h)
                radii = []
                for which in points:
                    try:
                        radii.append(spectral_radius(cfg, which))
                    except (ArithmeticError, ValueError, OverflowError):  # the loop left its domain
                        radii.append(float("inf"))
                out[(method, n, h)] = tuple(radii)
    return out


def main(argv=None) -> int:
    """``python -m ftq_fmu.stability``: the radius map of the sensitivity grid, for both holds."""
    import argparse

    from .options import TOOL_EXIT_CODES
    from .systems import tuned_differentiator

    ap = argparse.ArgumentParser(
        epilog=TOOL_EXIT_CODES, prog="python -m ftq_fmu.stability", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument(
        "--hold",
        choices=["first", "zero", "both"],
        default="both",
        help="the sub-steps' input hold: first (the ramp between samples, the FMUs'), zero (flat), both (default)",
    )
    a = ap.parse_args(argv)
    gains, _ = tuned_differentiator()
    holds = ["zero", "first"] if a.hold == "both" else [a.hold]
    for hold in holds:
        print(f"hold = {hold}: spectral radius of the one-step map (hover / tracking)")
        for (method, n, h), (rh, rt) in radius_map(gains, SENS_STEPS, SENS_SUBSTEPS, SENS_METHODS, hold).items():
            print(f"  {method:15s} sub-steps {n}  h = {h * 1e3:g} ms: {rh:.6f} / {rt:.6f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
