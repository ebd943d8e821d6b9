"""Plots of a run: tracking of X, Y, Z, psi; differentiator errors; attitude."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import OptionError
from .outputs import OutputFile
from .timeseries import TimeSeries


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


FORMATS = ("png", "pdf", "svg", "jpg", "jpeg", "eps", "ps", "tif", "tiff", "webp")


def reserve(path: str | Path) -> OutputFile:
    """Check a figure's path before any work (a known format, a writable place, no other writer)."""
    fmt = Path(path).suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise OptionError(f"plot {path}: unknown image format {fmt!r}; use one of {', '.join(FORMATS)}")
    return OutputFile(path, "plot")


def save(fig, path, pdf: bool = False, dpi: int = 100) -> Path:
    """Write ``fig`` to ``path`` (a path, or an ``OutputFile`` reserved by ``reserve``), whole or not at
    all, in the format its suffix names (and a PDF beside it), creating the folder; close it."""
    import io

    outs = [path if isinstance(path, OutputFile) else reserve(path)]
    try:
        if pdf:
            outs.append(reserve(outs[0].path.with_suffix(".pdf")))
        for out in outs:
            buf = io.BytesIO()
            fig.savefig(buf, format=out.path.suffix.lower().lstrip("."), dpi=dpi)
            out.write_bytes(buf.getvalue())
        for out in outs:
            out.commit()
    finally:
        for out in outs:
            out.discard()
        pyplot().close(fig)
    return outs[0].path


def plot_outputs(ts: TimeSeries, path: str | Path, title: str = "", limit: int = 12) -> Path:
    """The recorded numeric columns over time, one panel each (the first ``limit``), for any model."""
    plt = pyplot()
    names = [c for c, t in zip(ts.columns, ts.types) if c != "time" and t != "String"][:limit]
    cols = 3 if len(names) > 4 else max(1, len(names))
    rows = max(1, -(-len(names) // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 2.6 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names):
        ax.plot(ts.time, ts[name], drawstyle="steps-post" if ts.types[ts.columns.index(name)] != "Real" else None)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("t [s]")
    for ax in list(axes.flat)[len(names) :]:
        ax.axis("off")
    fig.suptitle(title or "recorded outputs")
    fig.tight_layout()
    return save(fig, path)


def plot_run(ts: TimeSeries, path: str | Path, title: str = "") -> Path:
    plt = pyplot()

    t = ts.time
    has_est = "differentiator.X_hat" in ts
    fig, axes = plt.subplots(2, 3 if has_est else 2, figsize=(14 if has_est else 10, 6.5), squeeze=False)
    ax = axes[0, 0]
    for ch, c in zip(("X", "Y", "Z"), ("C0", "C1", "C2")):
        ax.plot(t, ts[f"plant.{ch}"], color=c, label=ch)
        ax.plot(t, ts[f"reference.{ch}_d"], color=c, ls="--", lw=1, label=f"{ch}_d")
    ax.set(title="position [m] (z down)", xlabel="t [s]")
    ax.legend(ncol=2, fontsize=8)
    ax = axes[0, 1]
    ax.plot(t, ts["plant.psi"], label="psi")
    ax.plot(t, ts["reference.psi_d"], ls="--", label="psi_d")
    ax.set(title="yaw [rad]", xlabel="t [s]")
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    for ch in ("X", "Y", "Z", "psi"):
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
        for ch in ("X", "Y", "Z", "psi"):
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
