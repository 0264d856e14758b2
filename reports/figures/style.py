"""The look every figure shares: colours, axis labels, legends, layout and saving.

Colours (Okabe and Ito's colour-blind-safe palette): theory (continuous and
sampled, told apart by line style), simulation and experiment keep the same
colour in every figure; the states of a sweep have a palette of their own
in which no two states share a hue. Legends sit outside the axes (below
them, or beside them), so that they never cover data; every axis label
carries its unit ("dimensionless" for wbar, abar). A figure is drawn once
and saved as PNG and SVG from the same drawing (`save_figure`). The
figures themselves are the family modules of `reports.figures`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import matplotlib

if not os.environ.get("MPLBACKEND"):  # a notebook's kernel names its inline backend there
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = [
    "COLORS",
    "STATE_COLORS",
    "FILE_COLORS",
    "FIGURE_FORMATS",
    "WBAR_LABEL",
    "ABAR_LABEL",
    "save_figure",
    "source_of",
]

#: One colour per source, the same in every figure (Okabe-Ito blue, vermilion, bluish green).
COLORS = {"theory": "#0072B2", "simulation": "#D55E00", "experiment": "#009E73"}
#: Final states of a sweep's cells (Okabe-Ito yellow, sky blue, reddish purple; grey).
STATE_COLORS = {
    "dual": "#DDDDDD",
    "mixed": "#F0E442",
    "undetermined": "#56B4E9",
    "runaway": "#CC79A7",
}
#: One colour per recording in a calibration (Okabe-Ito, starting with the experiment's).
FILE_COLORS = ("#009E73", "#E69F00", "#CC79A7", "#56B4E9", "#0072B2", "#D55E00", "#000000")
#: Axis labels, with their units.
WBAR_LABEL = r"frequency ratio $\bar\omega = \omega_v/\omega_r$ (dimensionless)"
ABAR_LABEL = r"coupling $\bar a = \sqrt{a_v a_r}$ (dimensionless)"
FIGURE_FORMATS = (".png", ".svg", ".pdf")


def save_figure(fig, path, metadata: dict | None = None, *, close: bool = True) -> Path:
    """Save by extension (PNG, SVG or PDF) with the provenance embedded.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path
        Ending in .png, .svg or .pdf.
    metadata : dict, optional
        Provenance, stored as JSON text in the file's metadata.
    close : bool
        Close the figure once saved.

    Returns
    -------
    Path
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in FIGURE_FORMATS:
        raise ValueError(f"plot: expected a file ending in .png, .svg or .pdf, found {str(p)!r}")
    text = json.dumps(metadata or {}, allow_nan=False)
    if ext == ".png":
        md = {"Software": "interreality", "Description": text}
    elif ext == ".svg":
        md = {"Creator": "interreality", "Description": text}
    else:
        md = {"Creator": "interreality", "Subject": text}
    from stability import written_beside

    with written_beside(p) as tmp:  # a failed or killed save leaves the old file whole
        fig.savefig(tmp, metadata=md, dpi=150 if ext == ".png" else None, format=ext[1:])
    if close:
        plt.close(fig)
    return p


def new_figure(width_in: float, height_in: float):
    """A figure with constrained layout (room is made for legends outside the axes)."""
    return plt.figure(figsize=(width_in, height_in), layout="constrained")


def legend_below(fig, handles=None, labels=None, *, ncol: int = 2, fontsize: float = 7):
    """One legend for the whole figure, below its axes (it covers no data)."""
    if handles is None:
        handles, labels = [], []
        for ax in fig.axes:
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                if lab not in labels and not lab.startswith("_"):
                    handles.append(h)
                    labels.append(lab)
    if not handles:
        return None
    # as many columns as fit the figure's width (long labels: fewer columns)
    renderer = fig.canvas.get_renderer() if hasattr(fig.canvas, "get_renderer") else None
    for n in range(min(ncol, len(handles)), 0, -1):
        leg = fig.legend(
            handles, labels, loc="outside lower center", ncol=n, fontsize=fontsize, frameon=False
        )
        if n == 1 or renderer is None:
            return leg
        if leg.get_window_extent(renderer).width <= 0.98 * fig.bbox.width:
            return leg
        leg.remove()
    return leg


def finite(x) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in x], float)


def source_of(metadata: dict) -> str:
    """'simulation' for the sim backend, 'experiment' for hardware or an emulator."""
    return "simulation" if metadata.get("backend", "sim") == "sim" else "experiment"


def state_markers(ax, x, y, states, label, names, ms) -> None:
    """Experimental points: filled where mixed, open where not locked."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    mixed = np.array([s == "mixed" for s in states], bool)
    e = COLORS["experiment"]
    ax.plot(x[mixed], y[mixed], "o", color=e, ms=ms, ls="none", label=f"{label} ({names[0]})")
    ax.plot(
        x[~mixed],
        y[~mixed],
        "o",
        mfc="white",
        color=e,
        ms=ms,
        ls="none",
        label=f"{label} ({names[1]})",
    )


def own_axes(ax, width_in: float, height_in: float):
    """``(fig, ax, own)``: a new figure of this size with one axes, or the given axes' figure."""
    if ax is None:
        fig = new_figure(width_in, height_in)
        return fig, fig.add_subplot(), True
    return ax.figure, ax, False


def finish(fig, ax, own: bool, path, metadata, *, handles=None, labels=None, ncol: int = 2):
    """The end of a one-axes figure: its legend, and the file when ``path`` is given.

    In axes given by the caller the legend goes inside them (``loc="best"``)
    and nothing is saved; in the figure's own axes one legend goes below
    them (`legend_below`) and, with ``path``, the figure is saved with
    ``metadata`` (`save_figure`).

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    if not own:
        if handles is None:
            ax.legend(fontsize=7, loc="best")
        else:
            ax.legend(handles, labels, fontsize=7, loc="best")
        return fig
    legend_below(fig, handles, labels, ncol=ncol)
    if path is not None:
        return save_figure(fig, path, metadata)
    return fig
