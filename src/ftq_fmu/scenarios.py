"""The paper's experiments (Sec. 5) as named scenarios, their figures (Figs. 4-13) and a report.

Every scenario runs through the real FMUs and master:

| scenario      | runs                                                                 | figures        |
|---------------|----------------------------------------------------------------------|----------------|
| fl_vs_pid     | ``system.ssp`` and ``ssp/system_pid.ssp``                             | fig04          |
| estimation    | ``system.ssp`` (initial errors 1 m on X, Y, 0.1 rad on psi; T_max 2.65 s) | fig05, 06, 07 |
| noise         | ``system.ssp --parameter-set noise`` (noise 0.001 on the differentiator's inputs) | fig08 ... fig12 |
| impulse       | ``system.ssp --scenario ssp/scenarios/impulse.toml``                  | fig13          |
| sensitivity   | a sweep of ``system.ssp`` over the step h and the differentiator sub-steps | sensitivity |
| claims        | ``claims.py``: convergence from an offset, a fast lateral move      | claim_offset, claim_tilt |

The figure numbers are the paper's (Figs. 9-12: one channel each); report.md opens with the
claims table (``claims.claims``).

``ftq-figures --out DIR`` runs them all and writes ``DIR/figNN.png`` (and ``.pdf``) and
``DIR/report.md``.  ``build_all`` returns, for each figure, the arrays it plotted, so tests can
compare them with the runs' results.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import textwrap
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import claims
from .core.differentiator import GAIN_GROUPS, DifferentiatorGains, settling_time_bound
from .core.differentiator import VARIABLES as DIFFERENTIATOR
from .core.trajectory import OUTPUT_CHANNELS
from .errors import FtqError
from .interrupts import handled
from .metrics import run_metrics
from .outputs import OutputSet
from .plots import pyplot, save
from .sweep.executors import worker_init
from .systems import NOISE_SET, REPO, SSP_DIR, archive_path, noise_alpha

CH = tuple(ch for ch, _ in OUTPUT_CHANNELS)
IMPULSE = SSP_DIR / "scenarios" / "impulse.toml"
IMPULSE_WINDOW = (15.0, 15.1)
RECOVERY_S = 8.0  # the impulse scenario must be back below 1e-2 within this many seconds
CRITERION = 1e-2  # the project's criterion: max tracking error after 10 s below this, on every channel
ALPHAS = (2.0, 4.0, 6.0, 8.0, 9.0, 10.0, 15.0, 20.0, 40.0)  # the robustness map's alpha axis
AMPLITUDES = (0.0, 1e-5, 1e-4, 1e-3)  # and its noise axis
NOISE_NOTE = (
    "Why not alpha = 40 with noise: the certificate holds at every alpha (L_j scales as alpha^j), but the "
    "noise that reaches the estimates grows with the gains. At alpha = 40 the acceleration estimates the "
    "state reconstruction needs (sin theta, sin phi from X'', Y'' over zeta) carry so much noise that the "
    "arcsin argument leaves (-1, 1) and the controller stops (run noise_alpha40 below: its exit status, "
    "stop time and the RMS of the X'' estimate). The noise scenario uses the largest alpha that passes at "
    "noise 0.001 on the robustness map (its figures below)."
)


@dataclass
class Run:
    name: str
    ssp: Path
    stop: float
    scenario: Path | None = None
    parameter_set: str | None = None  # the SSD's parameter sets of this name (default: the first)
    parameters: dict = field(default_factory=dict)
    result: object = None  # the RunResult; for a failed run, a namespace holding the partial results
    wall: float = 0.0
    status: str = "ok"
    error: str = ""
    metrics: object = None  # run_metrics after 10 s, computed once when the run ends

    def command(self) -> str:
        cmd = f"python master/run.py {_rel(self.ssp)} --stop {self.stop:g}"
        if self.parameter_set:
            cmd += f" --parameter-set {self.parameter_set}"
        if self.scenario:
            cmd += f" --scenario {_rel(self.scenario)}"
        return cmd + "".join(f" --set {k}={v!r}" for k, v in self.parameters.items())


def _rel(p: Path) -> str:
    try:
        return str(Path(p).resolve().relative_to(REPO))
    except (TypeError, ValueError):
        return str(p)


@dataclass
class Figure:
    name: str
    title: str
    lines: dict = field(default_factory=dict)  # panel -> label -> (x, y): exactly what was plotted
    path: Path | None = None
    log: bool = False
    vlines: dict = field(default_factory=dict)  # label -> x
    note: str = ""
    log_panels: tuple = ()  # panels with a log y axis (``log``: all)


def runs() -> list[Run]:
    from .studies import tuned_parameters

    return [
        Run("fl", archive_path("system"), 40.0),
        Run("fl_true", archive_path("system_true"), 40.0),
        Run("pid", archive_path("system_pid"), 40.0),
        Run("noise", archive_path("system"), 40.0, parameter_set=NOISE_SET),
        Run(
            "noise_alpha40",
            archive_path("system"),
            40.0,
            parameter_set=NOISE_SET,
            parameters=tuned_parameters(0.02, 40.0),
        ),
        Run("impulse", archive_path("system"), 30.0, IMPULSE),
        Run("impulse_true", archive_path("system_true"), 30.0, IMPULSE),
    ]


def err(ts, ch):
    return ts[f"plant.{ch}"] - ts[f"reference.{ch}_d"]


def est_err(ts, ch):
    return ts[f"differentiator.{ch}_hat"] - ts[f"plant.{ch}"]


def true_derivative(ts, ch, k):
    """The k-th derivative of the plant's true (noise-free, smooth) output, by central differences."""
    y = ts[f"plant.{ch}"]
    for _ in range(k):
        y = np.gradient(y, ts.time)
    return y


def figures(res: dict) -> list[Figure]:
    fl, flt, pid, noise, imp, impt = (
        res[k].result.results for k in ("fl", "fl_true", "pid", "noise", "impulse", "impulse_true")
    )
    t = fl.time
    figs = []
    f = Figure("fig04", "Fig. 4: tracking error, FL controller (estimated and true state) vs hierarchical PID")
    for ch in CH:
        f.lines[f"e_{ch}"] = {
            "FL (differentiator)": (t, err(fl, ch)),
            "FL (true state)": (flt.time, err(flt, ch)),
            "PID": (pid.time, err(pid, ch)),
        }
    figs.append(f)
    t_max = float(fl["differentiator.T_max"][-1])
    f = Figure(
        "fig05",
        f"Fig. 5: |estimation error| (first 5 s), mu = 0.02, alpha = 40, T_max = {t_max:.2f} s",
        log=True,
        vlines={"T_max": t_max},
        note="after T_max what is left is the one-step coupling lag |dy/dt| h (the differentiator "
        "sees y(t_k) while the plant is at t_k + h), not estimation error",
    )
    zoom = t <= 5.0
    h = float(t[1] - t[0])
    for ch in CH:
        lag = np.abs(true_derivative(fl, ch, 1)) * h
        f.lines[f"|{ch}_hat - {ch}|"] = {
            "|error|": (t[zoom], np.abs(est_err(fl, ch))[zoom]),
            "one-step lag |dy/dt| h": (t[zoom], lag[zoom]),
        }
    figs.append(f)
    f = Figure("fig06", "Fig. 6: closed-loop outputs and references")
    for ch in CH:
        f.lines[ch] = {ch: (t, fl[f"plant.{ch}"]), f"{ch}_d": (t, fl[f"reference.{ch}_d"])}
    figs.append(f)
    f = Figure("fig07", "Fig. 7: pitch and roll")
    f.lines["attitude [rad]"] = {"theta": (t, fl["plant.theta"]), "phi": (t, fl["plant.phi"])}
    figs.append(f)
    tn = noise.time
    na = float(noise["differentiator.T_max"][-1])
    tag = f"noise 0.001, certified gains at alpha = {noise_alpha():g} (T_max = {na:.2f} s)"
    f = Figure(
        "fig08",
        f"Fig. 8: errors with measurement noise, {tag}, zero initial errors",
        note="derivative truths: central differences of the plant's noise-free output",
    )
    names = ("", "d", "d2", "d3")
    for k in range(4):
        panel = {}
        for ch in CH:
            if ch == "psi" and k >= 2:
                continue
            est = noise[f"differentiator.{names[k]}{ch}_hat"]
            panel[ch] = (tn, est - true_derivative(noise, ch, k))
        f.lines[f"{names[k] or 'y'}_hat - {names[k] or 'y'} (order {k})"] = panel
    f.lines["tracking errors"] = {ch: (tn, err(noise, ch)) for ch in CH}
    f.lines["pitch and roll [rad]"] = {"theta": (tn, noise["plant.theta"]), "phi": (tn, noise["plant.phi"])}
    figs.append(f)
    for n, ch in zip(range(9, 13), CH):  # the paper: one figure per channel
        f = Figure(f"fig{n:02d}", f"Fig. {n}: channel {ch} with measurement noise, {tag}")
        f.lines[ch] = {ch: (tn, noise[f"plant.{ch}"]), f"{ch}_d": (tn, noise[f"reference.{ch}_d"])}
        f.lines[f"e_{ch}"] = {"error": (tn, err(noise, ch))}
        orders = dict(OUTPUT_CHANNELS)[ch]
        f.lines[f"estimation errors of {ch}"] = {
            f"{names[k] or ''}{ch}_hat": (
                tn,
                noise[f"differentiator.{names[k]}{ch}_hat"] - true_derivative(noise, ch, k),
            )
            for k in range(min(orders, 2))
        }
        figs.append(f)
    ti = imp.time
    f = Figure(
        "fig13",
        f"Fig. 13: impulsive perturbation during [{IMPULSE_WINDOW[0]}, {IMPULSE_WINDOW[1]}) s",
        note=IMPULSE_NOTE,
    )
    for ch in CH:
        f.lines[f"e_{ch}"] = {"FL (differentiator)": (ti, err(imp, ch)), "FL (true state)": (impt.time, err(impt, ch))}
    figs.append(f)
    return figs


IMPULSE_NOTE = (
    "Z moves although the kick has no vertical component: the kick changes X'' and Y'' faster than the "
    "differentiator follows, so the reconstructed attitude and the FL law's thrust (coupled through Delta) are "
    "briefly wrong; with the true state Z stays put."
)


def draw(fig: Figure, out: Path) -> Path:
    plt = pyplot()

    n = len(fig.lines)
    cols = 2 if n > 1 else 1
    rows = math.ceil(n / cols)
    mfig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 3.2 * rows), squeeze=False, layout="constrained")
    for ax, (panel, lines) in zip(axes.flat, fig.lines.items()):
        for label, (x, y) in lines.items():
            ax.plot(x, y, label=label, lw=1.2)
        ax.set(title=panel, xlabel="t [s]")
        if fig.log:
            ax.set_yscale("log")
            ax.set_ylim(1e-9, None)
        elif panel in fig.log_panels:
            ax.set_yscale("log")
            ax.set_ylim(1e-7, None)
        for label, x in fig.vlines.items():
            ax.axvline(x, color="k", ls=":", lw=1, label=label)
        if fig.name == "fig13":
            ax.axvspan(*IMPULSE_WINDOW, color="r", alpha=0.2)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    width = int(12 * 6 * cols)  # characters of 10 pt text across the figure: every word inside the image
    text = "\n".join([*textwrap.wrap(fig.title, width), *textwrap.wrap(fig.note, width)])
    mfig.suptitle(text, fontsize=10)
    fig.path = save(mfig, out / f"{fig.name}.png", pdf=True)
    return fig.path


def _heat(ax, grid, xt, yt, labels, xlabel, ylabel, title):
    ax.imshow(grid, origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(len(xt)), xt)
    ax.set_yticks(range(len(yt)), yt)
    for (i, j), text in np.ndenumerate(labels):
        dark = not 0.25 < grid[i, j] < 0.75  # the ends of RdYlGn are dark: white text there
        ax.text(j, i, text, ha="center", va="center", fontsize=8, color="white" if dark else "black")
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)


def _sweep_rows(spec, out: Path, workers: int) -> list[dict]:
    """Run a figure's sweep into ``out / spec.name`` (process pool, or serial for one worker)."""
    from .studies import run_sweep

    executor = "process" if workers > 1 else "serial"
    return run_sweep(spec, out / spec.name, executor, workers, progress=False).rows()


def sensitivity(out: Path, workers: int = 2):
    """h x differentiator sub-steps x integration scheme on the default system (certified gains)."""
    from .stability import SENS_METHODS, SENS_STEPS, SENS_SUBSTEPS
    from .studies import OPTIONS
    from .sweep.spec import SweepSpec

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
    from .stability import radius_map
    from .systems import tuned_differentiator

    radii = radius_map(tuned_differentiator()[0], hs, ns, methods, points=("hover",))
    radius = np.array([[[radii[(m, n, h)][0] for h in hs] for n in ns] for m in methods])
    plt = pyplot()

    mfig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    for k, ax in enumerate(axes):
        lab = np.array(
            [
                [f"{'stable' if stable[k, i, j] else 'unstable'}\nρ = {radius[k, i, j]:.5f}" for j in range(len(hs))]
                for i in range(len(ns))
            ]
        )
        _heat(
            ax,
            stable[k],
            [f"{h * 1e3:g}" for h in hs],
            [str(n) for n in ns],
            lab,
            "communication step h [ms]",
            "differentiator sub-steps",
            methods[k],
        )
    mfig.suptitle(
        "Sampling-time sensitivity (certified gains, alpha = 40, 12 s, RMS <= 1e-2); rho: spectral radius of the\n"
        "loop's one-step map at hover, injection linearised at |sigma| = 1 (ftq_fmu.stability)",
        fontsize=9,
    )
    mfig.tight_layout()
    path = save(mfig, out / "sensitivity.png")
    return {
        "steps": hs,
        "substeps": ns,
        "methods": methods,
        "stable": stable,
        "radius": radius,
        "rows": rows,
        "path": path,
    }


#: the FL controller's sampling periods of the multi-rate sweep (plant and differentiator at 1 ms)
CONTROLLER_STEPS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1)


def controller_sampling(out: Path, workers: int = 2, steps=CONTROLLER_STEPS, stop: float = 20.0):
    """The paper's "highly sensitive to sampling time" (Sec. 5), asked of the controller alone: the FL
    controller sampled at 1 to 100 ms (a multi-rate run: ``step_size.controller``) while the plant and
    the differentiator step at 1 ms; the tracking RMS of each case after the hold (t >= T_max + 5 s)."""
    from .studies import OPTIONS
    from .sweep.spec import SweepSpec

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
    channels = ("X", "Y", "Z", "psi")
    rms = {ch: [float(r[f"rms_{ch}"]) if r["status"] == "ok" else math.nan for r in rows] for ch in channels}
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for ch in channels:
        ax.loglog([p * 1e3 for p in periods], rms[ch], "o-", label=ch)
    failed = [p * 1e3 for p, r in zip(periods, rows) if r["status"] != "ok"]
    for p in failed:
        ax.axvline(p, color="red", ls="--", lw=1)
    ax.set(
        xlabel="FL controller sampling period [ms] (plant, differentiator: 1 ms)",
        ylabel="tracking RMS after the hold [m, rad]",
        title="Sensitivity to the controller's sampling time (multi-rate co-simulation)"
        + ("\nred: the run failed" if failed else ""),
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = save(fig, out / "controller_sampling.png")
    return {"periods": periods, "rms": rms, "status": [r["status"] for r in rows], "rows": rows, "path": path}


SENSITIVITY_NOTE = (
    "The differentiator's sub-steps see the measurement as the ramp between two samples (a first-order "
    "hold). Holding each sample flat over the sub-steps, as before, made the near-infinitely stiff "
    "injection follow the staircase of the samples, and the loop diverged with 2 or more sub-steps and "
    "with RK4 (spectral radius of the one-step map above 1, python -m ftq_fmu.stability --hold zero)."
)


#: T_max * alpha of the certified chain (m = 4, the table's mu): the robustness map's alpha axis in seconds
T_MAX_TIMES_ALPHA = settling_time_bound(4, DifferentiatorGains().mu, 1.0)


def robustness_map(out: Path, workers: int = 2, alphas=ALPHAS, amplitudes=AMPLITUDES, stop: float = 40.0):
    """Beyond the paper: alpha x noise amplitude with certified gains (the committed certificate scaled),
    zero initial errors; pass = max tracking error after 10 s below CRITERION on every channel."""
    from .studies import OPTIONS
    from .sweep.spec import SweepSpec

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
    plt = pyplot()

    mfig, ax = plt.subplots(figsize=(9, 4))
    shown = np.log10(np.where(np.isfinite(worst), worst, 1.0))
    im = ax.imshow(shown, origin="lower", cmap="viridis_r", aspect="auto", vmin=-6, vmax=0)
    for (i, j), w in np.ndenumerate(worst):
        ax.text(
            j,
            i,
            ("stopped" if not np.isfinite(w) else f"{w:.0e}") + ("\npass" if passed[i, j] else "\nFAIL"),
            ha="center",
            va="center",
            fontsize=7,
            color="w" if passed[i, j] else "r",
        )
    ax.set_xticks(range(len(alphas)), [f"{a:g}" for a in alphas])
    ax.set_yticks(range(len(amplitudes)), [f"{a:g}" for a in amplitudes])
    ax.set(
        xlabel=f"alpha (certified gains scaled; T_max = {T_MAX_TIMES_ALPHA:g} / alpha s)",
        ylabel="noise amplitude",
        title=f"Robustness: max tracking error after 10 s (pass < {CRITERION:g}), zero initial errors",
    )
    mfig.colorbar(im, ax=ax, label="log10 max error")
    mfig.tight_layout()
    path = save(mfig, out / "robustness.png")
    best = {a: max([al for al, ok in zip(alphas, passed[i]) if ok], default=None) for i, a in enumerate(amplitudes)}
    return {
        "alphas": list(alphas),
        "amplitudes": list(amplitudes),
        "worst": worst,
        "passed": passed,
        "largest_passing_alpha": best,
        "rows": rows,
        "path": path,
    }


def _differentiator_config(run: Run, diff: dict | None, plant: dict) -> dict | None:
    """L, L_psi, mu, alpha, T_max, method and initial errors of the run's differentiator (None without one);
    ``diff``, ``plant``: the components' parameter values (``component_values``)."""
    if diff is None:
        return None
    p = dict(diff)
    p.update({k.split(".", 1)[1]: v for k, v in run.parameters.items() if k.startswith("differentiator.")})
    L, L_psi = ([p[n] for n in DIFFERENTIATOR.group(GAIN_GROUPS[m])] for m in (4, 2))
    cfg = {
        "L": L,
        "L_psi": L_psi,
        "mu": p["mu"],
        "alpha": p["alpha"],
        "T_max": settling_time_bound(4, p["mu"], p["alpha"]),
        "method": p.get("method"),
        "initial_errors": {ch: p.get(f"{ch}_hat0", 0.0) - plant.get(f"{ch}0", 0.0) for ch in CH},
    }
    cfg["certificate"] = None
    for path in sorted((SSP_DIR / "parameters").glob("*.m4.cert.json")):
        c = json.loads(path.read_text())
        if np.allclose(c["L"], L, rtol=1e-9, atol=0) and c["alpha"] == p["alpha"]:
            cfg["certificate"] = _rel(path)
            break
    return cfg


def component_values(system, name: str) -> dict:
    """A component's parameter values in a run: its FMU's start values, with its bound sets over them."""
    from .fmu.build import read_start_values

    comp = system.components[name]
    return {**read_start_values(comp.fmu_path), **{k: p.value for k, p in comp.parameters.items()}}


def report_entry(run: Run) -> dict:
    """One scenario of report.json."""
    from .ssp.reader import load_system, open_package

    ts, m = run.result.results, run.metrics
    with open_package(run.ssp) as root:
        system = load_system(root, parameter_set=run.parameter_set)
        plant = component_values(system, "plant")
        diff = component_values(system, "differentiator") if "differentiator" in system.components else None
    amp = run.parameters.get("plant.noise_amplitude", plant["noise_amplitude"])
    seed = run.parameters.get("plant.noise_seed", plant["noise_seed"])
    fin = lambda v: None if v is None or not math.isfinite(v) else float(v)  # noqa: E731
    return {
        "name": run.name,
        "command": run.command(),
        "differentiator": _differentiator_config(run, diff, plant),
        "noise_amplitude": amp,
        "noise_seed": seed,
        "max_error_after_10s": {ch: fin(m.max_error.get(ch)) for ch in CH},
        "rms_error_after_10s": {ch: fin(m.rms.get(ch)) for ch in CH},
        "settling_s": {ch: fin(m.settling.get(ch)) for ch in CH},
        "estimation_error_floor": {ch: fin(m.floor.get(ch)) for ch in CH},
        "end_time": float(ts.time[-1]) if len(ts.time) else None,
        "exit_status": run.status,
        "error": run.error,
    }


def scenario_table(name: str, run: Run) -> list[str]:
    m = run.metrics
    lines = [
        f"### {name}",
        "",
        f"`{run.command()}`" if not run.parameters else f"`{run.command()[:160]} ...`",
        "",
        "| channel | RMS error (t > 10 s) | max error (t > 10 s) | settling [s] | T_max [s] |",
        "|---|---|---|---|---|",
    ]
    for ch in CH:
        st = m.settling.get(ch)
        tm = f"{m.t_max:.3f}" if m.t_max is not None else "–"
        if st is None:
            settle = "–"
        elif not m.settles(ch):  # under noise the error never stays below the tolerance: say so, with its floor
            settle = f"n/a (error floor {m.floor.get(ch, math.nan):.2e} > {m.tol:g})"
        else:
            settle = f"{st:.3f}"
        lines.append(
            f"| {ch} | {m.rms.get(ch, math.nan):.3e} | {m.max_error.get(ch, math.nan):.3e} | {settle} | {tm} |"
        )
    if m.max_theta is not None:
        lines += ["", f"max |θ| = {math.degrees(m.max_theta):.3f}°, max |φ| = {math.degrees(m.max_phi):.3f}°"]
    lines += [
        "",
        f"exit status: {run.status}{(' - ' + run.error[:300]) if run.error else ''}; wall time {run.wall:.1f} s",
        "",
    ]
    return lines


TITLES = {
    "fl": "FL controller (estimation, Figs. 4-7)",
    "fl_true": "FL controller on the true state (Fig. 4)",
    "pid": "PID baseline (Fig. 4)",
    "noise": "measurement noise 0.001, certified gains at alpha = {noise_alpha:g} (Figs. 8-12)",
    "noise_alpha40": "measurement noise 0.001, certified gains at alpha = 40 (evidence: it cannot meet the criterion)",
    "impulse": "impulsive perturbation (Fig. 13)",
    "impulse_true": "impulsive perturbation, true state (Fig. 13)",
}


def execute(run: Run) -> Run:
    """Run one scenario through the FMUs; a failing FMU ends it with its partial results and status."""
    from types import SimpleNamespace

    import ftq_fmu

    from .errors import FmuError

    t0 = time.perf_counter()
    try:
        run.result = ftq_fmu.run(
            run.ssp,
            parameter_set=run.parameter_set,
            stop=run.stop,
            scenario=run.scenario,
            parameters=run.parameters or None,
            variables="all",
        )
    except FmuError as exc:
        run.result = SimpleNamespace(results=exc.partial)
        run.status, run.error = f"failed (exit {exc.exit_code})", str(exc).replace("\n", " ")
    run.wall = time.perf_counter() - t0
    run.metrics = run_metrics(run.result.results, t_from=10.0)
    return run


def _execute_in_fresh_process(run: Run, tries: int = 2) -> Run:
    """One scenario in a new (spawned) process; a worker that dies is retried once, then reported."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    for attempt in range(tries):
        try:
            context = multiprocessing.get_context("spawn")  # the worker dies with this process (worker_init)
            with ProcessPoolExecutor(1, context, initializer=worker_init, initargs=(os.getpid(),)) as pool:
                return pool.submit(execute, run).result()
        except BrokenProcessPool as exc:
            if attempt + 1 == tries:
                raise FtqError(f"scenario {run.name}: its worker process died twice ({exc})") from exc
    raise AssertionError("unreachable")


def run_isolated(todo: list[Run], workers: int = 2):
    """Run each scenario in a process of its own, ``workers`` at a time, yielding each as it ends: an FMU
    that fails (the alpha = 40 noise run stops at a singularity) cannot disturb another run or the
    process that draws the figures."""
    from concurrent.futures import ThreadPoolExecutor, as_completed

    from .systems import ensure_system

    for r in todo:  # build once, here, before the workers open the archives
        ensure_system(r.ssp)
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        for fut in as_completed([pool.submit(_execute_in_fresh_process, r) for r in todo]):
            yield fut.result()


def build_all(out: Path, workers: int = 2, progress: bool = True, robustness: bool = True) -> dict:
    """Run every scenario, draw every figure, write report.md and report.json; return what was made."""
    out = Path(out)
    outs = OutputSet()  # the reports are checked and locked before the runs, written at the end
    outs.add(out / "report.md", "report")
    outs.add(out / "report.json", "report")
    try:
        return _build_all(out, workers, progress, robustness, outs)
    finally:
        outs.discard()


def _build_all(out: Path, workers: int, progress: bool, robustness: bool, outs: OutputSet) -> dict:
    from tqdm import tqdm

    res = {}
    todo = runs() + claims.runs(Run, archive_path)
    with tqdm(total=len(todo) + 2 + robustness, desc="scenarios", unit="run", disable=not progress) as bar:
        for r in run_isolated(todo, workers):
            res[r.name] = r
            bar.update(1)
        sens = sensitivity(out, workers)
        bar.update(1)
        sampling = controller_sampling(out, workers)
        bar.update(1)
        rob = robustness_map(out, workers) if robustness else None
        bar.update(1)
    figs = figures(res) + claims.figures(res, Figure)
    for f in figs:
        draw(f, out)
    report = [
        "# Reproduction of the paper's Sec. 5",
        "",
        "Generated by `ftq-figures`; every run goes through the FMUs and the master.",
        "",
    ]
    res = {r.name: res[r.name] for r in todo}  # in the table's order
    claimed = claims.claims(res, sens, IMPULSE_WINDOW)
    report += claims.report_lines(claimed)
    for name, run in res.items():
        if name in TITLES:
            report += scenario_table(TITLES[name].format(noise_alpha=noise_alpha()), run)
    n40 = res["noise_alpha40"].result.results
    acc = n40["differentiator.d2X_hat"] - true_derivative(n40, "X", 2) if len(n40.time) > 2 else np.array([np.nan])
    evidence = {
        "end_time": float(n40.time[-1]) if len(n40.time) else 0.0,
        "status": res["noise_alpha40"].status,
        "rms_d2X_hat_error": float(np.sqrt(np.mean(acc**2))),
    }
    report += [
        "### why the noise scenario does not use alpha = 40",
        "",
        NOISE_NOTE,
        "",
        f"Measured: the alpha = 40 noise run ends at t = {evidence['end_time']:.3f} s "
        f"({evidence['status']}); the RMS error of its X'' estimate is {evidence['rms_d2X_hat_error']:.3g} m/s².",
        "",
    ]
    ok = int(sens["stable"].sum())
    report += [
        "### sampling-time sensitivity",
        "",
        f"{ok} of {sens['stable'].size} (scheme, h, sub-steps) combinations stable; see `sensitivity.png`. "
        + SENSITIVITY_NOTE,
        "",
    ]
    worst = {p: max(sampling["rms"][ch][i] for ch in sampling["rms"]) for i, p in enumerate(sampling["periods"])}
    report += [
        "### the controller's sampling time (multi-rate)",
        "",
        "The FL controller sampled every 1 to 100 ms while the plant and the differentiator step at 1 ms "
        "(`step_size.controller`, a multi-rate co-simulation as libcosim runs it); largest tracking RMS "
        "after the hold: "
        + ", ".join(
            f"{p * 1e3:g} ms: {'failed' if st != 'ok' else f'{worst[p]:.3g}'}"
            for p, st in zip(sampling["periods"], sampling["status"])
        )
        + ". See `controller_sampling.png`.",
        "",
    ]
    if rob is not None:
        report += [
            "### robustness map (beyond the paper)",
            "",
            "Largest alpha meeting the criterion, by noise amplitude: "
            + ", ".join(f"{a:g}: {b if b is None else f'{b:g}'}" for a, b in rob["largest_passing_alpha"].items())
            + ". See `robustness.png`.",
            "",
        ]
    report += [f"![{f.name}]({f.path.name})" for f in figs] + ["![sensitivity](sensitivity.png)"]
    report += ["![controller sampling](controller_sampling.png)"]
    report += ["![robustness](robustness.png)", ""] if rob is not None else [""]
    outs.add(out / "report.md").write_text("\n".join(report))
    data = {
        "claims": [{k: _jsonable(v) for k, v in c.items()} for c in claimed],
        "scenarios": [report_entry(r) for r in res.values()],
        "noise_alpha40_evidence": evidence,
        "noise_note": NOISE_NOTE,
        "impulse_note": IMPULSE_NOTE,
        "controller_sampling": {
            "periods": sampling["periods"],
            "rms": {ch: [_jsonable(v) for v in vs] for ch, vs in sampling["rms"].items()},
            "status": sampling["status"],
        },
    }
    if rob is not None:
        data["robustness"] = {
            "alphas": rob["alphas"],
            "amplitudes": rob["amplitudes"],
            "max_error": [[None if not math.isfinite(v) else v for v in row] for row in rob["worst"]],
            "passed": rob["passed"].tolist(),
            "largest_passing_alpha": {str(k): v for k, v in rob["largest_passing_alpha"].items()},
        }
    outs.add(out / "report.json").write_text(json.dumps(data, indent=2) + "\n")
    outs.commit()
    return {
        "runs": res,
        "figures": {f.name: f for f in figs},
        "sensitivity": sens,
        "controller_sampling": sampling,
        "robustness": rob,
        "report": out / "report.md",
        "report_json": out / "report.json",
        "evidence": evidence,
        "claims": claimed,
    }


def _jsonable(value):
    """JSON data: inf and nan as None, numpy numbers as floats."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="ftq-figures", description="Run the paper's experiments and draw Figs. 4-13.")
    ap.add_argument("--out", type=Path, default=Path("results/figures"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--no-robustness", action="store_true", help="skip the alpha x noise map (36 runs)")
    a = ap.parse_args(argv)

    try:
        with handled():
            done = build_all(a.out, a.workers, progress=not a.quiet, robustness=not a.no_robustness)
    except FtqError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    if not a.quiet:
        print(f"report: {done['report']}, {done['report_json']}")
        for f in done["figures"].values():
            print(f"figure: {f.path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
