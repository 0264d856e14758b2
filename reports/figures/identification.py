"""The identification from the tongue: the runs on the phase diagram, the likelihood contours.

`plot_identification` draws two panels: the nominal (wbar, abar) plane with
the runs used (marker and colour by final state), the adaptive design's
choices in order (numbered, joined by a thin line, each on a ring coloured
by its place in the order, viridis from dark to light), and the fitted
sampled-data edges with their 1 sigma band (`ident.fitted_edges`); and the
(f_r, beta) plane with the fit's likelihood contours at 1, 2 and 3 sigma
(`ident.likelihood_grid`), the estimate, and beside it a decay calibration
or a response-curve estimate with their error bars when given.
"""

from __future__ import annotations

import numpy as np

from . import style
from .style import ABAR_LABEL, COLORS, STATE_COLORS, WBAR_LABEL, legend_below, new_figure

__all__ = ["EDGES_LABEL", "ORDER_LABEL", "plot_identification"]

#: label of the drawn fitted edges (one line each: low and high)
EDGES_LABEL = "fitted sampled edges"
#: label of the rings behind the design's choices (their colours: the order)
ORDER_LABEL = "design's choice, ring dark (first) to light (last)"

_MARKERS = {"mixed": "o", "dual": "s", "undetermined": "^", "runaway": "D"}


def plot_identification(
    path,
    *,
    wbar,
    abar,
    state,
    edges,
    grid,
    estimate: dict,
    choices=(),
    others=(),
    metadata: dict | None = None,
    ax=None,
):
    """Draw (and with ``path`` save) the identification figure.

    Parameters
    ----------
    path : str or Path or None
        PNG, SVG or PDF (`style.save_figure`); None returns the figure.
    wbar, abar : array_like, shape (n,)
        Nominal coordinates of the runs used (dimensionless).
    state : sequence of str, shape (n,)
        Their final states.
    edges : ident.FittedEdges
        The fitted edges on the nominal axes with their sigma.
    grid : ident.LikelihoodGrid or None
        The likelihood around the estimate (None: no contour panel data).
    estimate : dict
        ``f_r``, ``f_r_sigma``, ``beta``, ``beta_sigma`` of the tongue fit.
    choices : sequence of (wbar, abar)
        The adaptive design's chosen points, in order.
    others : sequence of (label, dict)
        Other estimates (decay calibration, response curve): ``f_r``,
        ``f_r_sigma``, ``beta``, ``beta_sigma``.
    metadata : dict, optional
        Provenance embedded in the file.
    ax : pair of Axes, optional
        Draw into these (nothing is saved).

    Returns
    -------
    Path or matplotlib.figure.Figure
    """
    if ax is None:
        fig = new_figure(9.0, 4.4)
        a1, a2 = fig.subplots(1, 2, width_ratios=(1.25, 1))
        own = True
    else:
        a1, a2 = ax
        fig, own = a1.figure, False
    w, a = np.asarray(wbar, float), np.asarray(abar, float)
    st = np.asarray(state, dtype=object).astype(str)
    for s in ("dual", "mixed", "undetermined", "runaway"):
        m = st == s
        if m.any():
            a1.plot(
                w[m],
                a[m],
                _MARKERS[s],
                ls="none",
                ms=4,
                mfc=STATE_COLORS[s],
                mec="#444444",
                mew=0.5,
                label=f"run: {s}",
            )
    ea = np.asarray(edges.abar, float)
    c = COLORS["theory"]
    for k, (e, s) in enumerate(
        ((edges.wbar_low, edges.low_sigma), (edges.wbar_high, edges.high_sigma))
    ):
        e, s = np.asarray(e, float), np.asarray(s, float)
        ok = np.isfinite(e)
        a1.plot(e[ok], ea[ok], "-", color=c, lw=1.2, label=EDGES_LABEL if k == 0 else "_edge")
        band = ok & np.isfinite(s)
        if band.any():
            a1.fill_betweenx(
                ea[band],
                (e - s)[band],
                (e + s)[band],
                color=c,
                alpha=0.25,
                lw=0,
                label=r"edges $\pm 1\sigma$" if k == 0 else "_band",
            )
    if len(choices):
        cw, ca = (np.asarray(x, float) for x in zip(*choices, strict=True))
        a1.plot(cw, ca, "-", color="#000000", lw=0.3, alpha=0.3, label="design's choices in order")
        # a ring behind each chosen run, coloured by its place in the order (numbered too)
        a1.scatter(
            cw,
            ca,
            c=np.arange(1, cw.size + 1),
            cmap="viridis",
            s=55,
            lw=0,
            zorder=1.5,
            label=ORDER_LABEL,
        )
        for i, (x, y) in enumerate(zip(cw, ca, strict=True)):
            # labels alternate above and below the row: neighbours near an edge stay apart
            dy = 3 if i % 2 == 0 else -7
            a1.annotate(str(i + 1), (x, y), xytext=(2, dy), textcoords="offset points", fontsize=5)
    a1.set_xlabel(WBAR_LABEL.replace("frequency ratio", "nominal frequency ratio"))
    a1.set_ylabel(ABAR_LABEL.replace("coupling", "nominal coupling"))
    a1.set_title("runs and fitted edges", fontsize=9)
    if grid is not None:
        F, B = np.meshgrid(grid.f_r, grid.beta, indexing="ij")
        D = np.where(np.isfinite(grid.delta), grid.delta, 1e9)
        styles = ("-", "--", ":")
        a2.contour(F, B, D, levels=list(grid.levels), colors=[c], linestyles=list(styles))
        for lvl, ls, name in zip(grid.levels, styles, ("1", "2", "3"), strict=True):
            lab = rf"ln L contour, {name} $\sigma$ ($\Delta$ = {lvl:.2f})"
            a2.plot([], [], ls, color=c, label=lab)
    a2.errorbar(
        [estimate["f_r"]],
        [estimate["beta"]],
        xerr=[estimate.get("f_r_sigma") or 0.0],
        yerr=[estimate.get("beta_sigma") or 0.0],
        fmt="o",
        color=c,
        ms=4,
        label="tongue estimate",
    )
    for (label, o), col in zip(others, (COLORS["experiment"], COLORS["simulation"]), strict=False):
        a2.errorbar(
            [o["f_r"]],
            [o["beta"]],
            xerr=[o.get("f_r_sigma") or 0.0],
            yerr=[o.get("beta_sigma") or 0.0],
            fmt="s",
            color=col,
            ms=4,
            label=label,
        )
    a2.set_xlabel(r"natural frequency $f_r$ [Hz]")
    a2.set_ylabel(r"damping $\beta$ [1/s]")
    a2.set_title("likelihood in (f_r, beta)", fontsize=9)
    a2.ticklabel_format(useOffset=False)
    if not own:
        a1.legend(fontsize=6, loc="best")
        a2.legend(fontsize=6, loc="best")
        return fig
    legend_below(fig, ncol=3)
    if path is not None:
        return style.save_figure(fig, path, metadata)
    return fig
