"""The project's figures, drawn in one place: a run of the quadrotor (``plot_run``), the paper's Figs. 4-13
(``draw``) and the maps made from sweeps.  The data each figure shows is computed
elsewhere (``experiments.figure_data``, ``experiments.maps``, a sweep's results); the engine's generic plots
(any recorded outputs, a sweep's metrics) are ``sspmaster.plotting``'s.  Every axis names its unit."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np

from sspmaster.plotting import FORMATS, plot_outputs, pyplot, reserve, save  # noqa: F401 - the figures' tools
from sspmaster.timeseries import TimeSeries

from .core.channels import CHANNELS, NAMES

FLOOR = 1e-16  # |error| below this is drawn at it on a log axis


def _with_reference(ax, t, y, ref, label: str, color: str) -> None:
    """An output (solid) and its reference (dotted, as the paper draws references), in one colour."""
    ax.plot(t, y, color=color, lw=1.3, label=label)
    ax.plot(t, ref, color=color, ls=":", lw=1.6, label=f"{label}_d")


def plot_run(ts: TimeSeries, path: str | Path, title: str = "") -> Path:
    """A quadrotor run: each position and yaw against its reference, the tracking and estimation errors,
    pitch and roll, the thrust u1 and the commands u2-u4, each on an axis of its own scale."""
    plt = pyplot()
    t = ts.time
    has_est = "differentiator.X_hat" in ts
    has_u = "controller.u1" in ts
    fig, axes = plt.subplots(3, 3, figsize=(14, 9), squeeze=False, layout="constrained")
    for ax, ch, color in zip(axes[0], ("X", "Y", "Z"), ("C0", "C1", "C2")):
        _with_reference(ax, t, ts[f"plant.{ch}"], ts[f"reference.{ch}_d"], ch, color)
        ax.set(title=f"{ch} (z down)" if ch == "Z" else ch, xlabel="t [s]", ylabel=f"{ch} [m]")
    ax = axes[1, 0]
    _with_reference(ax, t, np.degrees(ts["plant.psi"]), np.degrees(ts["reference.psi_d"]), "psi", "C3")
    ax.set(title="yaw", xlabel="t [s]", ylabel="psi [deg]")
    ax = axes[1, 1]
    for c in CHANNELS:
        e = np.abs(ts[f"plant.{c.name}"] - ts[f"reference.{c.name}_d"])
        ax.semilogy(t, np.maximum(e, FLOOR), label=f"{c.name} [{c.unit}]")
    ax.set(title="|tracking error|", xlabel="t [s]", ylabel="|error| [m, rad]")
    ax = axes[1, 2]
    ax.plot(t, np.degrees(ts["plant.theta"]), label="theta")
    ax.plot(t, np.degrees(ts["plant.phi"]), label="phi")
    ax.set(title="pitch and roll", xlabel="t [s]", ylabel="angle [deg]")
    ax = axes[2, 0]
    if has_est:
        for c in CHANNELS:
            e = np.abs(ts[f"differentiator.{c.name}_hat"] - ts[f"plant.{c.name}"])
            ax.semilogy(t, np.maximum(e, FLOOR), label=f"{c.name}_hat - {c.name} [{c.unit}]")
        if "differentiator.T_max" in ts:
            ax.axvline(ts["differentiator.T_max"][-1], color="k", ls=":", label="T_max")
        ax.set(title="|estimation error|", xlabel="t [s]", ylabel="|error| [m, rad]", xlim=(0, min(t[-1], 10.0)))
    else:
        ax.set_visible(False)
    for ax, names, label in ((axes[2, 1], ("u1",), "thrust u1"), (axes[2, 2], ("u2", "u3", "u4"), "u2, u3, u4")):
        if not has_u:
            ax.set_visible(False)
            continue
        for name in names:
            ax.plot(t, ts[f"controller.{name}"], label=name)
        ax.set(title=label, xlabel="t [s]", ylabel="force [N]")
    for ax in axes.flat:
        if ax.get_visible():
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return save(fig, path, dpi=110)


def _log_limits(lines: dict) -> tuple[float, float] | None:
    """The y range a log axis needs to show every line: from the 1st percentile of the positive
    values (never below 1e-16) to twice the largest."""
    values = np.concatenate([np.abs(np.asarray(y, dtype=float)) for _, y in lines.values()])
    values = values[np.isfinite(values) & (values > 0)]
    if values.size == 0:
        return None
    low = max(float(np.percentile(values, 1)), FLOOR)
    return 10 ** math.floor(math.log10(low)), 2 * float(values.max())


def draw(fig, out: Path, impulse_window: tuple | None = None) -> Path:
    """A figure of the paper (``experiments.figure_data.Figure``): its panels two abreast, references
    (labels ending ``_d``) dotted in their output's colour, log panels scaled to their data; the title and
    note wrapped inside the image; PNG and PDF."""
    plt = pyplot()
    n = len(fig.lines)
    cols = 2 if n > 1 else 1
    rows = math.ceil(n / cols)
    mfig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 3.2 * rows), squeeze=False, layout="constrained")
    for ax, (panel, lines) in zip(axes.flat, fig.lines.items()):
        colors = {}
        for label, (x, y) in lines.items():
            base = label[:-2] if label.endswith("_d") else None
            if base in colors:
                ax.plot(x, y, label=label, lw=1.6, ls=":", color=colors[base])
            else:
                colors[label] = ax.plot(x, y, label=label, lw=1.2)[0].get_color()
        ax.set(title=panel, xlabel="t [s]", ylabel=fig.ylabels.get(panel, ""))
        if fig.log or panel in fig.log_panels:
            ax.set_yscale("log")
            limits = _log_limits(lines)
            if limits:
                ax.set_ylim(*limits)
        for label, x in fig.vlines.items():
            ax.axvline(x, color="k", ls=":", lw=1, label=label)
        if impulse_window:
            ax.axvspan(*impulse_window, color="r", alpha=0.2)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    width = int(12 * 6 * cols)  # characters of 10 pt text across the figure: every word inside the image
    text = "\n".join([*textwrap.wrap(fig.title, width), *textwrap.wrap(fig.note, width)])
    mfig.suptitle(text, fontsize=10)
    fig.path = save(mfig, out / f"{fig.name}.png", pdf=True)
    return fig.path


def _text_color(rgba) -> str:
    """Black on a light cell, white on a dark one (relative luminance of the cell's colour)."""
    r, g, b = rgba[:3]
    return "black" if 0.2126 * r + 0.7152 * g + 0.0722 * b > 0.45 else "white"


def heat(ax, grid, xt, yt, labels, xlabel, ylabel, title, cmap="RdYlGn", vmin=0.0, vmax=1.0):
    """A labelled heat map: ``grid`` coloured, ``labels`` written in each cell in a colour that reads."""
    im = ax.imshow(grid, origin="lower", cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
    ax.set_xticks(range(len(xt)), xt)
    ax.set_yticks(range(len(yt)), yt)
    for (i, j), text in np.ndenumerate(labels):
        color = _text_color(im.cmap(im.norm(grid[i, j])))
        ax.text(j, i, text, ha="center", va="center", fontsize=7, color=color)
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    return im


def sensitivity_figure(data: dict, out: Path) -> Path:
    """The sampling-time sensitivity map (``experiments.maps.sensitivity``): stable or not, and the
    spectral radius, per step, sub-steps and scheme."""
    plt = pyplot()
    hs, ns, methods, stable, radius = (data[k] for k in ("steps", "substeps", "methods", "stable", "radius"))
    mfig, axes = plt.subplots(1, 2, figsize=(11, 4.6), layout="constrained")
    for k, ax in enumerate(axes):
        lab = np.array(
            [
                [f"{'stable' if stable[k, i, j] else 'unstable'}\nρ = {radius[k, i, j]:.5f}" for j in range(len(hs))]
                for i in range(len(ns))
            ]
        )
        xt, yt = [f"{h * 1e3:g}" for h in hs], [str(n) for n in ns]
        heat(ax, stable[k], xt, yt, lab, "communication step h [ms]", "differentiator sub-steps [-]", methods[k])
    mfig.suptitle(
        "Sampling-time sensitivity (certified gains, alpha = 40, 12 s, RMS <= 1e-2); rho: spectral radius of the\n"
        "loop's one-step map at hover, injection linearised at |sigma| = 1 (ftq_fmu.stability)",
        fontsize=9,
    )
    return save(mfig, out / "sensitivity.png")


def controller_sampling_figure(data: dict, out: Path) -> Path:
    """The tracking RMS against the FL controller's sampling period (``experiments.maps.controller_sampling``)."""
    plt = pyplot()
    periods, rms, status = data["periods"], data["rms"], data["status"]
    fig, ax = plt.subplots(figsize=(6.4, 4.4), layout="constrained")
    for ch in NAMES:
        ax.loglog([p * 1e3 for p in periods], rms[ch], "o-", label=ch)
    failed = [p * 1e3 for p, s in zip(periods, status) if s != "ok"]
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
    return save(fig, out / "controller_sampling.png")


def robustness_figure(data: dict, out: Path, criterion: float, t_max_times_alpha: float) -> Path:
    """The robustness map (``experiments.maps.robustness_map``): the worst tracking error after 10 s
    per alpha and noise amplitude, and whether it passes."""
    plt = pyplot()
    alphas, amplitudes, worst, passed = (data[k] for k in ("alphas", "amplitudes", "worst", "passed"))
    mfig, ax = plt.subplots(figsize=(9, 4), layout="constrained")
    shown = np.log10(np.where(np.isfinite(worst), worst, 1.0))
    labels = np.array(
        [
            [
                ("stopped" if not np.isfinite(w) else f"{w:.2e}") + ("\npass" if ok else "\nFAIL")
                for w, ok in zip(row_w, row_p)
            ]
            for row_w, row_p in zip(worst, passed)
        ]
    )
    im = heat(
        ax,
        shown,
        [f"{a:g}" for a in alphas],
        [f"{a:g}" for a in amplitudes],
        labels,
        f"alpha [1/s] (certified gains scaled; T_max = {t_max_times_alpha:g} / alpha s)",
        "noise amplitude [m, rad]",
        f"Robustness: max tracking error after 10 s (pass < {criterion:g}), zero initial errors",
        cmap="viridis_r",
        vmin=-6,
        vmax=0,
    )
    mfig.colorbar(im, ax=ax, label="log10 of the max error [log10 m]")
    return save(mfig, out / "robustness.png")


def sampling_figure(data: dict, out: Path) -> Path:
    """The sampling study (``experiments.sampling``): the linearised loop's decay rate ln(rho)/h against h
    for each input hold and scheme, and the FMUs' tracking RMS of the certified scheme against h, per mu."""
    from .experiments.sampling import HOLD_NAMES, HOLDS, PASS_RMS, SCHEMES, decay_rate

    plt = pyplot()
    steps, mus, rho = data["steps"], data["mus"], data["radius"]
    ms = [h * 1e3 for h in steps]
    fig, (left, right) = plt.subplots(1, 2, figsize=(13, 6.5), layout="constrained")
    styles = {"first": "-", "zero": ":"}
    for k, (method, n) in enumerate(SCHEMES):
        for hold in HOLDS:
            for mu, marker in zip((mus[0], mus[-1]), ("o", "s")):
                rate = [decay_rate(rho[(hold, method, n, mu, h)], h) for h in steps]
                label = f"{method} x{n}, {HOLD_NAMES[hold]} hold, mu = {mu:g}"
                left.plot(ms, rate, styles[hold], marker=marker, ms=3, color=f"C{k}", label=label, lw=1)
    left.axhline(0.0, color="k", lw=0.8)
    left.set_xscale("log")
    left.set_yscale("symlog", linthresh=1.0)
    left.set(
        xlabel="communication step h [ms]",
        ylabel="decay rate ln(rho) / h [1/s] (< 0: stable)",
        title=f"Linearised sampled loop at hover (alpha = {data['alpha']:g})",
    )
    left.legend(fontsize=7, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.14))
    rms = data["fmu_rms"]
    for i, mu in enumerate(mus):
        shown = np.where(np.isfinite(rms[i]), rms[i], np.nan)
        right.loglog(ms, shown, "o-", label=f"mu = {mu:g}")
        failed = [m for m, v in zip(ms, rms[i]) if not np.isfinite(v)]
        right.plot(failed, [1.0] * len(failed), "x", color=f"C{i}", ms=8)
    right.axhline(PASS_RMS, color="r", ls="--", lw=1, label="criterion")
    right.set(
        xlabel="communication step h [ms]",
        ylabel="largest tracking RMS after 10 s [m, rad]",
        title="FMUs, certified scheme (implicit Euler, 1 sub-step)\nx: the run stopped",
    )
    right.grid(True, which="both", alpha=0.3)
    right.legend(fontsize=8)
    return save(fig, out / "sampling.png")
