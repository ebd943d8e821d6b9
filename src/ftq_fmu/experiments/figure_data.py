"""The data of Figs. 4-13, from the runs' results: exactly the arrays each figure plots (tests compare them),
each panel with its y-axis label and unit."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.channels import BY_NAME as CHANNEL
from ..core.channels import NAMES as CH
from ..core.channels import derivative_unit
from ..systems import noise_alpha
from .registry import IMPULSE_WINDOW, Run  # noqa: F401


@dataclass
class Figure:
    """One figure: its panels' lines, exactly as plotted, and how they are drawn (``plots.draw``)."""

    name: str
    title: str
    lines: dict = field(default_factory=dict)  # panel -> label -> (x, y): exactly what was plotted
    path: Path | None = None
    log: bool = False
    vlines: dict = field(default_factory=dict)  # label -> x
    note: str = ""
    log_panels: tuple = ()  # panels with a log y axis (``log``: all)
    ylabels: dict = field(default_factory=dict)  # panel -> its y-axis label, with the unit in brackets

    def panel(self, name: str, ylabel: str, lines: dict) -> None:
        """Add a panel: its lines (label -> (x, y)) and its y-axis label."""
        self.lines[name] = lines
        self.ylabels[name] = ylabel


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


def unit(ch: str, k: int = 0) -> str:
    """``[m/s2]``: the bracketed unit of the k-th derivative of channel ``ch``."""
    return f"[{derivative_unit(CHANNEL[ch].unit, k)}]"


def _estimate_error(ts, ch, k):
    """The k-th derivative estimate of ``ch`` minus the true k-th derivative."""
    return ts[f"differentiator.{CHANNEL[ch].names('_hat', k)[k]}"] - true_derivative(ts, ch, k)


def _attitude_deg(ts) -> dict:
    return {"theta": (ts.time, np.degrees(ts["plant.theta"])), "phi": (ts.time, np.degrees(ts["plant.phi"]))}


def fig04(fl, flt, pid) -> Figure:
    """Fig. 4: tracking errors, FL on the estimates and on the true state, and the PID (log |e|)."""
    f = Figure(
        "fig04",
        "Fig. 4: |tracking error|, FL controller (estimated and true state) vs hierarchical PID",
        log=True,
    )
    for ch in CH:
        f.panel(
            f"e_{ch}",
            f"|{ch} - {ch}_d| {unit(ch)}",
            {
                "FL (differentiator)": (fl.time, np.abs(err(fl, ch))),
                "FL (true state)": (flt.time, np.abs(err(flt, ch))),
                "PID": (pid.time, np.abs(err(pid, ch))),
            },
        )
    return f


def fig05(fl) -> Figure:
    """Fig. 5: the estimation errors of the first 5 s, beside the one-step coupling lag."""
    t = fl.time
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
        f.panel(
            f"|{ch}_hat - {ch}|",
            f"|{ch}_hat - {ch}| {unit(ch)}",
            {"|error|": (t[zoom], np.abs(est_err(fl, ch))[zoom]), "one-step lag |dy/dt| h": (t[zoom], lag[zoom])},
        )
    return f


def fig06(fl) -> Figure:
    """Fig. 6: each output and its reference (dotted, as the paper draws it)."""
    f = Figure("fig06", "Fig. 6: closed-loop outputs (solid) and references (dotted)")
    for ch in CH:
        f.panel(
            ch, f"{ch} {unit(ch)}", {ch: (fl.time, fl[f"plant.{ch}"]), f"{ch}_d": (fl.time, fl[f"reference.{ch}_d"])}
        )
    return f


def fig07(fl) -> Figure:
    """Fig. 7: pitch and roll."""
    f = Figure("fig07", "Fig. 7: pitch and roll")
    f.panel("attitude", "angle [deg]", _attitude_deg(fl))
    return f


ORDER_NAMES = ("y", "dy", "d2y", "d3y")


def fig08(noise, tag: str) -> Figure:
    """Fig. 8: with measurement noise, the errors of every derivative order, tracking, attitude."""
    f = Figure(
        "fig08",
        f"Fig. 8: errors with measurement noise, {tag}, zero initial errors",
        note="derivative truths: central differences of the plant's noise-free output; "
        "X, Y, Z in m (and m/s, ...), psi in rad (and rad/s)",
    )
    tn = noise.time
    for k, name in enumerate(ORDER_NAMES):
        orders = {ch: (tn, _estimate_error(noise, ch, k)) for ch in CH if k < CHANNEL[ch].order}
        f.panel(f"{name}_hat - {name} (order {k})", f"error [m/s{k}, rad/s{k}]" if k else "error [m, rad]", orders)
    f.panel("tracking errors", "error [m, rad]", {ch: (tn, err(noise, ch)) for ch in CH})
    f.panel("pitch and roll", "angle [deg]", _attitude_deg(noise))
    return f


def fig_channel(n: int, ch: str, noise, tag: str) -> Figure:
    """Figs. 9-12: one channel with measurement noise: output, tracking error, each estimate's error."""
    tn = noise.time
    f = Figure(f"fig{n:02d}", f"Fig. {n}: channel {ch} with measurement noise, {tag}")
    f.panel(ch, f"{ch} {unit(ch)}", {ch: (tn, noise[f"plant.{ch}"]), f"{ch}_d": (tn, noise[f"reference.{ch}_d"])})
    f.panel(f"e_{ch}", f"{ch} - {ch}_d {unit(ch)}", {"error": (tn, err(noise, ch))})
    for k in range(CHANNEL[ch].order):
        name = CHANNEL[ch].names("_hat", k)[k]
        f.panel(f"{name} error", f"{name} error {unit(ch, k)}", {name: (tn, _estimate_error(noise, ch, k))})
    return f


def fig13(imp, impt) -> Figure:
    """Fig. 13: the tracking errors around an impulsive perturbation."""
    f = Figure(
        "fig13",
        f"Fig. 13: impulsive perturbation during [{IMPULSE_WINDOW[0]}, {IMPULSE_WINDOW[1]}) s",
        note=IMPULSE_NOTE,
    )
    for ch in CH:
        f.panel(
            f"e_{ch}",
            f"{ch} - {ch}_d {unit(ch)}",
            {"FL (differentiator)": (imp.time, err(imp, ch)), "FL (true state)": (impt.time, err(impt, ch))},
        )
    return f


def figures(res: dict) -> list[Figure]:
    """Figs. 4-13 from the experiments' results."""
    fl, flt, pid, noise, imp, impt = (
        res[k].result.results for k in ("fl", "fl_true", "pid", "noise", "impulse", "impulse_true")
    )
    na = float(noise["differentiator.T_max"][-1])
    tag = f"noise 0.001, certified gains at alpha = {noise_alpha():g} (T_max = {na:.2f} s)"
    channels = [fig_channel(n, ch, noise, tag) for n, ch in zip(range(9, 13), CH)]  # the paper: a figure each
    return [fig04(fl, flt, pid), fig05(fl), fig06(fl), fig07(fl), fig08(noise, tag), *channels, fig13(imp, impt)]


IMPULSE_NOTE = (
    "Z moves although the kick has no vertical component: the kick changes X'' and Y'' faster than the "
    "differentiator follows, so the reconstructed attitude and the FL law's thrust (coupled through Delta) are "
    "briefly wrong; with the true state Z stays put."
)
