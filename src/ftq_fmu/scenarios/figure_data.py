"""The data of Figs. 4-13, from the runs' results: exactly the arrays each figure plots (tests compare them)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.channels import BY_NAME as CHANNEL
from ..core.channels import NAMES as CH
from ..systems import noise_alpha
from .registry import IMPULSE_WINDOW, Run  # noqa: F401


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
            if k < CHANNEL[ch].order:  # the estimates reach the order r - 1
                est = noise[f"differentiator.{CHANNEL[ch].names('_hat', k)[k]}"]
                panel[ch] = (tn, est - true_derivative(noise, ch, k))
        f.lines[f"{names[k] or 'y'}_hat - {names[k] or 'y'} (order {k})"] = panel
    f.lines["tracking errors"] = {ch: (tn, err(noise, ch)) for ch in CH}
    f.lines["pitch and roll [rad]"] = {"theta": (tn, noise["plant.theta"]), "phi": (tn, noise["plant.phi"])}
    figs.append(f)
    for n, ch in zip(range(9, 13), CH):  # the paper: one figure per channel
        f = Figure(f"fig{n:02d}", f"Fig. {n}: channel {ch} with measurement noise, {tag}")
        f.lines[ch] = {ch: (tn, noise[f"plant.{ch}"]), f"{ch}_d": (tn, noise[f"reference.{ch}_d"])}
        f.lines[f"e_{ch}"] = {"error": (tn, err(noise, ch))}
        orders = CHANNEL[ch].order
        f.lines[f"estimation errors of {ch}"] = {
            f"{names[k] or ''}{ch}_hat": (
                tn,
                noise[f"differentiator.{CHANNEL[ch].names('_hat', k)[k]}"] - true_derivative(noise, ch, k),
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
