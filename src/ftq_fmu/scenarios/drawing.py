"""Drawing a figure's data (``figure_data.Figure``) and the maps' heat grids."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np

from ..plots import pyplot, save
from .figure_data import Figure
from .registry import IMPULSE_WINDOW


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


def heat(ax, grid, xt, yt, labels, xlabel, ylabel, title):
    ax.imshow(grid, origin="lower", cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(len(xt)), xt)
    ax.set_yticks(range(len(yt)), yt)
    for (i, j), text in np.ndenumerate(labels):
        dark = not 0.25 < grid[i, j] < 0.75  # the ends of RdYlGn are dark: white text there
        ax.text(j, i, text, ha="center", va="center", fontsize=8, color="white" if dark else "black")
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
