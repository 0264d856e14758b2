"""A sweep's state map, with the theory's and the simulated edges over it."""

from __future__ import annotations

import numpy as np

from .style import ABAR_LABEL, COLORS, STATE_COLORS, WBAR_LABEL, finish, own_axes

__all__ = ["plot_sweep"]


_STATE_ORDER = ("dual", "mixed", "undetermined", "runaway")


def plot_sweep(ds, path=None, *, continuous=None, sampled=None, edges=None, ax=None):
    """State map of a sweep with the continuous, sampled and simulated boundaries.

    Parameters
    ----------
    ds : xarray.Dataset
        A sweep (`rig.sweep`).
    path : str or Path, optional
    continuous, sampled : stability.TongueBoundary, optional
    edges : stability.TongueBoundary or list of dict, optional
        The simulated edges to draw: a boundary, or its rows (``abar``, ``wbar_low``,
        ``wbar_high``, as in the sweep's JSON ``boundaries``; refined ones with
        ``--refine``); default: the grid's own edges (`rig.grid_edges`).
    ax : matplotlib.axes.Axes, optional
        Draw into these axes (then nothing is saved).

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from rig import grid_edges
    from stability import TongueBoundary

    fig, ax, own = own_axes(ax, 6.4, 5.4)
    w, a = ds["wbar"].values, ds["abar"].values
    st = np.where(ds["state"].values < 0, np.nan, ds["state"].values.astype(float))
    cmap = ListedColormap([STATE_COLORS[k] for k in _STATE_ORDER])
    if w.size > 1 and a.size > 1:
        ax.pcolormesh(w, a, st, cmap=cmap, vmin=-0.5, vmax=3.5, shading="nearest")
    else:
        ww, aa = np.meshgrid(w, a)
        ok = np.isfinite(st)
        ax.scatter(ww[ok], aa[ok], c=st[ok], cmap=cmap, vmin=-0.5, vmax=3.5, marker="s", s=30)
    c = COLORS["theory"]
    for b, ls, lab in (
        (continuous, ":", "linear theory, continuous"),
        (sampled, "-", "linear theory, sampled"),
    ):
        if b is not None:
            ax.plot(b.wbar_low, b.abar, ls, color=c, lw=1.3, label=lab)
            ax.plot(b.wbar_high, b.abar, ls, color=c, lw=1.3)
    refined = edges is not None
    if edges is None:
        edges = grid_edges(ds)
    if not isinstance(edges, TongueBoundary):
        edges = TongueBoundary.from_rows(edges)
    s = COLORS["simulation"]
    what = "simulation: mixed edge" + ("" if refined else " (midpoint)")
    ax.plot(edges.wbar_low, edges.abar, "o", mfc="none", color=s, ms=3.5, label=what)
    ax.plot(edges.wbar_high, edges.abar, "o", mfc="none", color=s, ms=3.5)
    present = {int(v) for v in np.unique(st[np.isfinite(st)])}
    handles = [
        Patch(facecolor=STATE_COLORS[k], edgecolor="0.5", lw=0.4, label=f"final state: {k}")
        for i, k in enumerate(_STATE_ORDER)
        if i in present
    ]
    if np.isnan(st).any():
        handles.append(Patch(facecolor="white", edgecolor="0.5", lw=0.4, label="not computed"))
    h, lab = ax.get_legend_handles_labels()
    ax.set_xlabel(WBAR_LABEL)
    ax.set_ylabel(ABAR_LABEL)
    if w.size > 1:
        half = 0.5 * float(np.min(np.diff(np.unique(w))))
        ax.set_xlim(float(w.min()) - half, float(w.max()) + half)
    ax.set_title(f"sweep of {w.size} x {a.size} runs", fontsize=9)
    labels = [p.get_label() for p in handles] + lab
    return finish(fig, ax, own, path, dict(ds.attrs), handles=handles + h, labels=labels)
