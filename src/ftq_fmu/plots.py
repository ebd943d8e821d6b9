"""Plots of a run: tracking of X, Y, Z, psi; differentiator errors; attitude."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sspmaster.plotting import FORMATS, plot_outputs, pyplot, reserve, save  # noqa: F401 - the figures' tools
from sspmaster.timeseries import TimeSeries

from .core.channels import CHANNELS, NAMES


def plot_run(ts: TimeSeries, path: str | Path, title: str = "") -> Path:
    plt = pyplot()

    t = ts.time
    has_est = "differentiator.X_hat" in ts
    fig, axes = plt.subplots(2, 3 if has_est else 2, figsize=(14 if has_est else 10, 6.5), squeeze=False)
    ax = axes[0, 0]
    positions = [c.name for c in CHANNELS if c.unit == "m"]
    angles = [c.name for c in CHANNELS if c.unit == "rad"]
    for ch, c in zip(positions, ("C0", "C1", "C2")):
        ax.plot(t, ts[f"plant.{ch}"], color=c, label=ch)
        ax.plot(t, ts[f"reference.{ch}_d"], color=c, ls="--", lw=1, label=f"{ch}_d")
    ax.set(title="position [m] (z down)", xlabel="t [s]")
    ax.legend(ncol=2, fontsize=8)
    ax = axes[0, 1]
    for ch in angles:
        ax.plot(t, ts[f"plant.{ch}"], label=ch)
        ax.plot(t, ts[f"reference.{ch}_d"], ls="--", label=f"{ch}_d")
    ax.set(title="yaw [rad]", xlabel="t [s]")
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    for ch in NAMES:
        e = np.abs(ts[f"plant.{ch}"] - ts[f"reference.{ch}_d"])
        ax.semilogy(t, np.maximum(e, 1e-16), label=ch)
    ax.set(title="|tracking error|", xlabel="t [s]")
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    ax.plot(t, np.degrees(ts["plant.theta"]), label="theta")
    ax.plot(t, np.degrees(ts["plant.phi"]), label="phi")
    ax.set(title="pitch and roll [deg]", xlabel="t [s]")
    ax.legend(fontsize=8)
    if has_est:
        ax = axes[0, 2]
        for ch in NAMES:
            e = np.abs(ts[f"differentiator.{ch}_hat"] - ts[f"plant.{ch}"])
            ax.semilogy(t, np.maximum(e, 1e-16), label=f"{ch}_hat - {ch}")
        if "differentiator.T_max" in ts:
            ax.axvline(ts["differentiator.T_max"][-1], color="k", ls=":", label="T_max")
        ax.set(title="|estimation error|", xlabel="t [s]", xlim=(0, min(t[-1], 10.0)))
        ax.legend(fontsize=8)
        ax = axes[1, 2]
        for i in range(1, 5):
            ax.plot(t, ts[f"controller.u{i}"], label=f"u{i}")
        ax.set(title="commands u [N]", xlabel="t [s]")
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save(fig, path, dpi=110)
