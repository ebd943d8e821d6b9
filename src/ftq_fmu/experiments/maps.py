"""The figures made from sweeps: the sampling-time sensitivity, the controller's sampling time, the robustness map."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..core.channels import NAMES as CH
from ..core.differentiator import DifferentiatorGains, settling_time_bound
from ..plots import controller_sampling_figure, robustness_figure, sensitivity_figure
from ..systems import NOISE_SET, REPO, SSP_DIR
from .registry import ALPHAS, AMPLITUDES, CRITERION


def _sweep_rows(spec, out: Path, workers: int) -> list[dict]:
    """Run a figure's sweep into ``out / spec.name`` (process pool, or serial for one worker)."""
    from ..studies import run_sweep

    executor = "process" if workers > 1 else "serial"
    return run_sweep(spec, out / spec.name, executor, workers, progress=False).rows()


def sensitivity(out: Path, workers: int = 2):
    """h x differentiator sub-steps x integration scheme on the default system (certified gains)."""
    from ..stability import SENS_METHODS, SENS_STEPS, SENS_SUBSTEPS
    from ..studies import OPTIONS
    from ..sweep.spec import SweepSpec

    spec = SweepSpec(
        base="system.ssp",
        stop=12.0,
        root=str(REPO or SSP_DIR),
        name="sensitivity",
        options={**OPTIONS, "pass_rms": 1e-2},
        parameters={
            "step": {"values": list(SENS_STEPS)},
            "differentiator.substeps": {"values": list(SENS_SUBSTEPS)},
            "differentiator.method": {"values": list(SENS_METHODS)},
        },
    )
    rows = _sweep_rows(spec, out, workers)
    hs = sorted({float(r["step"]) for r in rows})
    ns = sorted({int(float(r["differentiator.substeps"])) for r in rows})
    methods = SENS_METHODS
    stable = np.zeros((len(methods), len(ns), len(hs)))
    for r in rows:
        k = methods.index(r["differentiator.method"])
        i, j = ns.index(int(float(r["differentiator.substeps"]))), hs.index(float(r["step"]))
        stable[k, i, j] = 1.0 if r["status"] == "ok" and r["passed"] == "True" else 0.0
    from ..stability import radius_map
    from ..systems import tuned_differentiator

    radii = radius_map(tuned_differentiator()[0], hs, ns, methods, points=("hover",))
    radius = np.array([[[radii[(m, n, h)][0] for h in hs] for n in ns] for m in methods])
    data = {
        "steps": hs,
        "substeps": ns,
        "methods": methods,
        "stable": stable,
        "radius": radius,
        "rows": rows,
    }
    data["path"] = sensitivity_figure(data, out)
    return data


#: the FL controller's sampling periods of the multi-rate sweep (plant and differentiator at 1 ms)
CONTROLLER_STEPS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1)


def controller_sampling(out: Path, workers: int = 2, steps=CONTROLLER_STEPS, stop: float = 20.0):
    """The paper's "highly sensitive to sampling time" (Sec. 5), asked of the controller alone: the FL
    controller sampled at 1 to 100 ms (a multi-rate run: ``step_size.controller``) while the plant and
    the differentiator step at 1 ms; the tracking RMS of each case after the hold (t >= T_max + 5 s)."""
    from ..studies import OPTIONS
    from ..sweep.spec import SweepSpec

    spec = SweepSpec(
        base="system.ssp",
        stop=stop,
        root=str(REPO or SSP_DIR),
        name="controller_sampling",
        options={**OPTIONS, "pass_rms": 1e-2},
        parameters={"step_size.controller": {"values": list(steps)}},
    )
    rows = sorted(_sweep_rows(spec, out, workers), key=lambda r: float(r["step_size.controller"]))
    periods = [float(r["step_size.controller"]) for r in rows]
    rms = {ch: [float(r[f"rms_{ch}"]) if r["status"] == "ok" else math.nan for r in rows] for ch in CH}
    data = {"periods": periods, "rms": rms, "status": [r["status"] for r in rows], "rows": rows}
    data["path"] = controller_sampling_figure(data, out)
    return data


SENSITIVITY_NOTE = (
    "The differentiator's sub-steps see the measurement as the ramp between two samples (a first-order "
    "hold). Held flat over the sub-steps instead, the samples form a staircase whose sampling ripple the "
    "high-gain observer passes to its derivative estimates, and the loop diverges with 2 or more sub-steps "
    "and with RK4 (spectral radius of the one-step map above 1, python -m ftq_fmu.stability --hold zero)."
)

#: T_max * alpha of the certified chain (m = 4, the table's mu): the robustness map's alpha axis in seconds
T_MAX_TIMES_ALPHA = settling_time_bound(4, DifferentiatorGains().mu, 1.0)


def robustness_map(out: Path, workers: int = 2, alphas=ALPHAS, amplitudes=AMPLITUDES, stop: float = 40.0):
    """Beyond the paper: alpha x noise amplitude with certified gains (the committed certificate scaled),
    zero initial errors; pass = max tracking error after 10 s below CRITERION on every channel."""
    from ..studies import OPTIONS
    from ..sweep.spec import SweepSpec

    spec = SweepSpec(
        base="system.ssp",
        parameter_set=NOISE_SET,
        stop=stop,
        root=str(REPO or SSP_DIR),
        name="robustness",
        options={**OPTIONS, "tune_gains": True, "t_from": 10.0, "pass_rms": CRITERION},
        parameters={
            "differentiator.alpha": {"values": list(alphas)},
            "plant.noise_amplitude": {"values": list(amplitudes)},
        },
    )
    rows = _sweep_rows(spec, out, workers)
    worst = np.full((len(amplitudes), len(alphas)), np.inf)
    passed = np.zeros_like(worst, dtype=bool)
    for r in rows:
        i = amplitudes.index(float(r["plant.noise_amplitude"]))
        j = alphas.index(float(r["differentiator.alpha"]))
        if r["status"] == "ok":
            worst[i, j] = max(float(r[f"max_{ch}"]) for ch in CH)
            passed[i, j] = worst[i, j] < CRITERION
    best = {a: max([al for al, ok in zip(alphas, passed[i]) if ok], default=None) for i, a in enumerate(amplitudes)}
    data = {
        "alphas": list(alphas),
        "amplitudes": list(amplitudes),
        "worst": worst,
        "passed": passed,
        "largest_passing_alpha": best,
        "rows": rows,
    }
    data["path"] = robustness_figure(data, out, CRITERION, T_MAX_TIMES_ALPHA)
    return data
