"""Figures any run can have, for the generic master: the recorded outputs over time, a metric of many
runs against their parameters; and how every figure is written (a reserved path, whole or absent, any
matplotlib format)."""

from __future__ import annotations

from pathlib import Path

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


def plot_metric(rows: list[dict], params: list[str], metric: str, path: str | Path) -> Path:
    """One metric of a table of results (a sweep's cases) against the swept parameters: a line for one,
    a heat map for two, bars for none; written to ``path`` whole or not at all."""
    import numpy as np

    plt = pyplot()
    num = [p for p in params if all(_is_num(r[p]) for r in rows)]
    vals = np.array([float(r[metric]) if r[metric] not in ("", None) else np.nan for r in rows])
    fig, ax = plt.subplots(figsize=(6, 4.5), layout="constrained")
    if len(num) >= 2:
        xs = sorted({float(r[num[0]]) for r in rows})
        ys = sorted({float(r[num[1]]) for r in rows})
        grid = np.full((len(ys), len(xs)), np.nan)
        for r, v in zip(rows, vals):
            grid[ys.index(float(r[num[1]])), xs.index(float(r[num[0]]))] = v
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(xs)), [f"{x:.3g}" for x in xs])
        ax.set_yticks(range(len(ys)), [f"{y:.3g}" for y in ys])
        ax.set(xlabel=num[0], ylabel=num[1], title=f"{metric} (blank: failed)")
        fig.colorbar(im, ax=ax, label=metric)
    elif len(num) == 1:
        x = np.array([float(r[num[0]]) for r in rows])
        order = np.argsort(x)
        ax.plot(x[order], vals[order], "o-")
        ax.set(xlabel=num[0], ylabel=metric, title=metric)
    else:
        ax.bar(range(len(vals)), vals)
        ax.set(xlabel="case", ylabel=metric)
    return save(fig, path)


def _is_num(v) -> bool:
    try:
        float(v)
        return True
    except (TypeError, ValueError):
        return False
