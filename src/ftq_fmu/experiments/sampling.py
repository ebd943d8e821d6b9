"""The sampling study the paper's caution implies (Sec. 5: "highly sensitive to the sampling time and
value assignment of mu and alpha"): the communication step h from 0.5 to 100 ms, against mu over
the paper's range at alpha = 40, certified gains for each mu.

Two measurements:

- **the linearised loop** (``stability.radius_map``, no FMUs): the spectral radius rho of the sampled
  loop's one-step map at hover, and its decay rate ln(rho) / h [1/s] (negative: perturbations decay
  at that rate; rho alone tends to 1 as h shrinks), for both input holds of the sub-steps (the ramp
  between samples, which the FMUs implement, and the flat sample, for the record) and both
  integrators (implicit Euler, RK4) with 1 and 4 sub-steps;
- **the FMUs** (``runs``: ``system.ssp``, each in a process of its own): the certified scheme
  (implicit Euler, one sub-step) at every (h, mu), 12 s, the largest tracking RMS after 10 s
  against PASS_RMS.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

#: the communication steps [s] and mu values of the study
STEPS = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.04, 0.1)
MUS = (0.02, 0.05, 0.1)
ALPHA = 40.0
#: (integrator, sub-steps) of the linear analysis; the first is the certified scheme the FMUs sweep
SCHEMES = (("implicit_euler", 1), ("implicit_euler", 4), ("rk4", 1), ("rk4", 4))
HOLDS = ("first", "zero")  # the ramp between samples (the FMUs' scheme); the flat sample
HOLD_NAMES = {"first": "ramp", "zero": "flat"}
PASS_RMS = 1e-2


def gains_for(mu: float):
    """The certified differentiator gains at (mu, ALPHA) (``studies.tuned_parameters``)."""
    from ..core.differentiator import VARIABLES, DifferentiatorGains
    from ..fmu.declaration import core_parameters
    from ..studies import tuned_parameters

    values = {k.removeprefix("differentiator."): v for k, v in tuned_parameters(mu, ALPHA).items()}
    return DifferentiatorGains.from_parameters(core_parameters(VARIABLES, values))


def radii() -> dict:
    """{(hold, method, substeps, mu, h): rho} of the linearised loop at hover."""
    from ..stability import radius_map

    out = {}
    for mu in MUS:
        gains = gains_for(mu)
        for hold in HOLDS:
            for method, n in SCHEMES:
                for (_, _, h), (rho,) in radius_map(gains, STEPS, (n,), (method,), hold, points=("hover",)).items():
                    out[(hold, method, n, mu, h)] = rho
    return out


def step_text(h: float | None) -> str:
    """A step of the study as the report writes it: ``20 ms``, or ``none`` (no step of the study)."""
    return "none" if h is None else f"{h * 1e3:g} ms"


def decay_rate(rho: float, h: float) -> float:
    """ln(rho) / h [1/s]: the rate at which small perturbations of the sampled loop decay (< 0) or grow."""
    return math.log(rho) / h if rho > 0 and math.isfinite(rho) else math.inf


def run_name(mu: float, h: float) -> str:
    return f"sampling_mu{mu:g}_h{h * 1e3:g}ms"


def runs() -> list:
    """The certified scheme through the FMUs at every (h, mu): 12 s of ``system.ssp`` with the certified
    gains for mu scaled to ALPHA (solved once here, passed to each run)."""
    from ..studies import tuned_parameters
    from ..systems import archive_path
    from .registry import Run

    method, substeps = SCHEMES[0]
    out = []
    for mu in MUS:
        gains = {**tuned_parameters(mu, ALPHA), "differentiator.method": method, "differentiator.substeps": substeps}
        out += [Run(run_name(mu, h), archive_path("system"), 12.0, parameters=gains, step=h) for h in STEPS]
    return out


def sampling_study(done: dict, out: Path) -> dict:
    """Both measurements (the runs of ``runs`` in ``done``, by name), their figure
    (``plots.sampling_figure``) and the largest h up to which each scheme is stable at every mu."""
    from ..plots import sampling_figure

    rho = radii()
    tracks = np.zeros((len(MUS), len(STEPS)), dtype=bool)
    rms = np.full(tracks.shape, np.nan)
    for i, mu in enumerate(MUS):
        for j, h in enumerate(STEPS):
            run = done[run_name(mu, h)]
            worst = max(run.metrics.rms.values()) if run.status == "ok" else math.inf
            tracks[i, j] = worst <= PASS_RMS
            rms[i, j] = worst
    stable_up_to = {
        (hold, method, n): max(
            [h for h in STEPS if all(rho[(hold, method, n, mu, k)] < 1.0 for mu in MUS for k in STEPS if k <= h)],
            default=None,
        )
        for hold in HOLDS
        for method, n in SCHEMES
    }
    tracked = [h for j, h in enumerate(STEPS) if tracks[:, : j + 1].all()]
    data = {
        "steps": STEPS,
        "mus": MUS,
        "alpha": ALPHA,
        "radius": rho,
        "stable_up_to": stable_up_to,
        "fmu_tracks": tracks,
        "fmu_rms": rms,
        "fmus_track_up_to": max(tracked, default=None),
    }
    data["path"] = sampling_figure(data, out)
    return data
