"""The tongue in the (wbar, abar) plane: the theory's curves, the phase diagram (Fig. 3), l1.

`theory_curves` evaluates the continuous and sampled theory on fine abar
grids through their tips; `plot_tongue` draws them; `plot_phase_diagram`
draws the theory beside the simulated and experimental edges (the paper's
Fig. 3); `plot_criticality` the first Lyapunov coefficient along the edges.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import style
from .style import (
    ABAR_LABEL,
    COLORS,
    FILE_COLORS,
    WBAR_LABEL,
    legend_below,
    new_figure,
    own_axes,
    state_markers,
)

__all__ = [
    "TheoryCurves",
    "theory_curves",
    "plot_tongue",
    "edge_brackets",
    "plot_phase_diagram",
    "plot_criticality",
]


@dataclass(frozen=True)
class TheoryCurves:
    """The theory's edges as continuous curves, through the tip.

    Attributes
    ----------
    continuous_wbar, continuous_abar : ndarray
        The continuous tongue (dt = 0): low edge from the top down, its tip,
        high edge up (dimensionless).
    sampled_wbar, sampled_abar : ndarray or None
        The sampled-data tongue, likewise (None when the theory has no dt).
    """

    continuous_wbar: np.ndarray
    continuous_abar: np.ndarray
    sampled_wbar: np.ndarray | None
    sampled_abar: np.ndarray | None


def _through_tip(boundary, tip):
    a = np.asarray(boundary.abar, float)
    lo, hi = np.asarray(boundary.wbar_low, float), np.asarray(boundary.wbar_high, float)
    k = np.argsort(a)
    a, lo, hi = a[k], lo[k], hi[k]
    ok_lo, ok_hi = np.isfinite(lo), np.isfinite(hi)
    xs = [*lo[ok_lo][::-1]]
    ys = [*a[ok_lo][::-1]]
    if tip is not None and tip.abar is not None and np.isfinite(tip.abar):
        xs.append(tip.wbar)
        ys.append(tip.abar)
    xs += [*hi[ok_hi]]
    ys += [*a[ok_hi]]
    return np.array(xs), np.array(ys)


def theory_curves(result, n_continuous: int = 120, n_sampled: int = 32) -> TheoryCurves:
    """The theory's edges on a fine abar grid crowded towards the tip.

    The edges move as sqrt(abar - abar_tip) near the tip, so the grid is
    abar_tip + (abar_max - abar_tip) s^2 with s uniform in (0, 1]; with the
    tip itself, the curve reaches it. Continuous edges: the closed form
    (`stability.critical_wbar`); sampled: `stability.sampled_boundaries`
    (about 15 ms per abar, from the result's own tip), merged with the result's
    own rows: the curves pass through every edge of the result's JSON.

    Parameters
    ----------
    result : stability.TongueResult
    n_continuous, n_sampled : int
        Fine-grid points of each curve.

    Returns
    -------
    TheoryCurves
    """
    from stability import SampledTip, TongueBoundary, boundary_of, critical_wbar

    r = result.request
    amax = float(np.max(r.abar)) if np.max(r.abar) > 0 else 1.0
    s_c = np.linspace(0.0, 1.0, n_continuous + 1)[1:] ** 2

    def grid(tip, s):
        if tip is None or tip.abar is None or not np.isfinite(tip.abar) or tip.abar >= amax:
            return np.asarray(r.abar, float)
        return np.union1d(np.asarray(r.abar, float), tip.abar + (amax - tip.abar) * s)

    ctip = result.continuous_tip
    cb = critical_wbar(grid(ctip, s_c), r.beta, r.f_r, wbar_min=r.wbar_min, wbar_max=r.wbar_max)
    cw, ca = _through_tip(cb, ctip)
    sw = sa = None
    if result.sampled is not None:
        tip = result.tip
        s_s = np.linspace(0.0, 1.0, n_sampled + 1)[1:] ** 2
        fine = grid(tip, s_s)
        extra = np.setdiff1d(fine, np.asarray(result.sampled.abar, float))
        # the result's own tip: the fine rows need no search of their own
        sb = boundary_of(
            extra,
            r.model,
            wbar_min=r.wbar_min,
            wbar_max=r.wbar_max,
            tip=SampledTip(tip.wbar, tip.abar),
        )
        merged = TongueBoundary(  # the result's rows (the JSON's) and the fine rows
            np.concatenate([result.sampled.abar, sb.abar]),
            np.concatenate([result.sampled.wbar_low, sb.wbar_low]),
            np.concatenate([result.sampled.wbar_high, sb.wbar_high]),
            [*result.sampled.edge, *sb.edge],
        )
        sw, sa = _through_tip(merged, tip)
    return TheoryCurves(cw, ca, sw, sa)


def _sampled_label(r) -> str:
    label = f"linear theory, sampled (dt = {r.dt * 1e3:g} ms"
    if r.delay_steps:
        label += f", delay {r.delay_steps} steps"
    if r.velocity != "state":
        label += ", velocity from differences"
    return label + ")"


def _draw_theory(ax, result, curves: TheoryCurves) -> None:
    """Continuous (dotted) and sampled (solid) theory with the +-1 sigma band."""
    c = COLORS["theory"]
    ax.plot(
        curves.continuous_wbar,
        curves.continuous_abar,
        color=c,
        lw=1.5,
        ls=":",
        label="linear theory, continuous (dt = 0)",
    )
    band = result.continuous_band
    if curves.sampled_wbar is not None:
        ax.plot(
            curves.sampled_wbar,
            curves.sampled_abar,
            color=c,
            lw=1.3,
            ls="-",
            label=_sampled_label(result.request),
        )
        band = result.band
    if band is None:
        return
    b = band.boundary
    a = np.asarray(b.abar)
    valid = np.asarray(band.linear_valid, bool)
    drawn_lin = drawn_mc = False
    for edge, sig, pct in (
        (b.wbar_low, band.wbar_low_sigma, band.wbar_low_band),
        (b.wbar_high, band.wbar_high_sigma, band.wbar_high_band),
    ):
        edge = np.asarray(edge, float)
        ok = np.isfinite(edge) & np.isfinite(sig) & valid
        if ok.any():
            ax.fill_betweenx(a[ok], (edge - sig)[ok], (edge + sig)[ok], color=c, alpha=0.15, lw=0)
            drawn_lin = True
        # where linear propagation fails, the [16, 84] percentiles of the
        # Monte-Carlo edges of the same tongue (the JSON's wbar_*_band)
        pct = np.asarray(pct, float)
        mc = np.isfinite(edge) & np.all(np.isfinite(pct), axis=1) & ~valid
        if mc.any():
            ax.fill_betweenx(a[mc], pct[mc, 0], pct[mc, 1], color=c, alpha=0.08, lw=0)
            drawn_mc = True
    if drawn_lin:
        lab = r"$\pm 1\sigma$ ($\beta$, $f_r$), linear propagation"
        if np.isfinite(band.valid_above_abar):
            lab += f" (abar >= {band.valid_above_abar:.3g})"
        ax.fill_between([], [], color=c, alpha=0.15, label=lab)
    if drawn_mc:
        ax.fill_between(
            [],
            [],
            color=c,
            alpha=0.08,
            label=f"16-84 % of the {band.monte_carlo} tongue's edges (beta, f_r), Monte Carlo",
        )


def _fig2_points(ax) -> None:
    ax.plot([0.98], [0.19], "+", color="k", ms=7, zorder=4)
    ax.annotate(
        "Fig. 2 mixed", (0.98, 0.19), textcoords="offset points", xytext=(4, -9), fontsize=7
    )
    ax.plot([0.72], [0.22], "x", color="k", ms=5, zorder=4)
    ax.annotate(
        "Fig. 2 dual", (0.72, 0.22), textcoords="offset points", xytext=(-50, 3), fontsize=7
    )


def plot_tongue(result, path=None, *, metadata=None, ax=None, curves=None, legend=True):
    """The tongue in the (wbar, abar) plane: continuous and sampled theory.

    Parameters
    ----------
    result : stability.TongueResult
    path : str or Path, optional
        Where to save (PNG, SVG or PDF by extension); None to return the
        figure unsaved.
    metadata : dict, optional
        Provenance embedded in the file.
    ax : matplotlib.axes.Axes, optional
        Draw into an existing axes (then nothing is saved).
    curves : TheoryCurves, optional
        The fine curves (default: `theory_curves(result)`).
    legend : bool
        Draw a legend (below the figure when it is this function's own).

    Returns
    -------
    matplotlib.figure.Figure or Path
        The saved path when ``path`` is given.
    """
    fig, ax, own = own_axes(ax, 6.4, 5.2)
    _draw_theory(ax, result, curves or theory_curves(result))
    _fig2_points(ax)
    r = result.request
    ax.set_xlim(r.wbar_min, min(r.wbar_max, 2.0))
    ax.set_ylim(0.0, float(np.max(r.abar)) if np.max(r.abar) > 0 else 1.0)
    ax.set_xlabel(WBAR_LABEL)
    ax.set_ylabel(ABAR_LABEL)
    ax.set_title(
        rf"Arnold tongue, $\beta$ = {r.beta:g} 1/s, $f_r$ = {r.f_r:g} Hz (Region I inside)",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    if legend:
        if own:
            legend_below(fig, ncol=2)
        else:
            ax.legend(fontsize=7, loc="best")
    if own and path is not None:
        return style.save_figure(fig, path, metadata)
    return fig


def edge_brackets(edges, grid) -> np.ndarray:
    """Half-widths of the grid intervals that bracket each edge.

    An experimental edge is the midpoint of the last point of one state and
    the first of the other; the edge lies somewhere in that interval.

    Parameters
    ----------
    edges : array_like
        Edge positions in wbar (NaN where none).
    grid : array_like
        The wbar grid of the sweep.

    Returns
    -------
    ndarray
        Half the bracketing interval, same shape as ``edges`` (NaN where no edge).
    """
    g = np.unique(np.asarray(grid, float))
    e = np.asarray(edges, float)
    out = np.full(e.shape, np.nan)
    if g.size < 2:
        return out
    ok = np.isfinite(e)
    j = np.clip(np.searchsorted(g, e[ok]), 1, g.size - 1)
    out[ok] = 0.5 * (g[j] - g[j - 1])
    return out


def plot_phase_diagram(
    theory, path=None, *, simulation=None, experiments=(), curves=None, calibrated=None
):
    """The phase diagram (the paper's Fig. 3): theory, simulation and experiment.

    The theory is drawn as continuous curves through its tip; the simulated
    edges as open markers on top of it (they do not hide it); experimental
    edges with their bracket (the grid interval they lie in) as horizontal
    error bars; the x-range fits the data.

    Parameters
    ----------
    theory : stability.TongueResult
        Continuous and sampled linear theory with the band.
    path : str or Path, optional
    simulation : list of dict, optional
        Simulated edges, rows {"abar", "wbar_low", "wbar_high"} (None where undefined).
    experiments : sequence of dict
        {"label", "edges": rows as ``simulation`` or None, "grid": the wbar
        grid of the edges' sweep (for their brackets), "points": list of
        (wbar, abar, state)} per experimental input.
    curves : TheoryCurves, optional
        Default: `theory_curves(theory)`.
    calibrated : list of dict, optional
        Rows of the sampled theory at the calibrated pendulum and the rig's
        delay, on the experiment's wbar axis (report.json's
        ``theory_calibrated["boundaries"]``), drawn dash-dotted.

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    fig = new_figure(7.0, 6.2)
    ax = fig.add_subplot()
    curves = curves or theory_curves(theory)
    plot_tongue(theory, ax=ax, curves=curves, legend=False)
    xs = [0.72, 0.98]

    def edges(rows):
        a = np.array([r["abar"] for r in rows], float)
        lo = np.array([np.nan if r["wbar_low"] is None else r["wbar_low"] for r in rows])
        hi = np.array([np.nan if r["wbar_high"] is None else r["wbar_high"] for r in rows])
        return a, lo, hi

    if simulation:
        a, lo, hi = edges(simulation)
        s = COLORS["simulation"]
        ax.plot(
            lo,
            a,
            "o",
            mfc="none",
            mew=1.0,
            ms=4,
            color=s,
            ls="none",
            label="simulation (batch engine), refined edges",
            zorder=3,
        )
        ax.plot(hi, a, "o", mfc="none", mew=1.0, ms=4, color=s, ls="none", zorder=3)
        xs += [*lo[np.isfinite(lo)], *hi[np.isfinite(hi)]]
    if calibrated:
        a, lo, hi = edges(calibrated)
        c = COLORS["theory"]
        ax.plot(lo, a, "-.", color=c, lw=1.2, label="sampled theory, calibrated pendulum and delay")
        ax.plot(hi, a, "-.", color=c, lw=1.2)
    e = COLORS["experiment"]
    for k, ex in enumerate(experiments):
        mk = "^v<>Ds"[k % 6]
        if ex.get("edges"):
            a, lo, hi = edges(ex["edges"])
            for j, v in enumerate((lo, hi)):
                xerr = edge_brackets(v, ex["grid"]) if ex.get("grid") is not None else None
                ok = np.isfinite(v)
                ax.errorbar(
                    v[ok],
                    a[ok],
                    xerr=None if xerr is None else xerr[ok],
                    fmt=mk,
                    color=e,
                    ms=5,
                    capsize=2.5,
                    lw=1.0,
                    zorder=3,
                    label=ex["label"] + ": edges, bar = grid bracket" if j == 0 else None,
                )
                xs += [*(v[ok] - (0 if xerr is None else xerr[ok]))]
                xs += [*(v[ok] + (0 if xerr is None else xerr[ok]))]
        pts = ex.get("points") or []
        if pts:
            w = np.array([p[0] for p in pts], float)
            aa = np.array([p[1] for p in pts], float)
            states = [p[2] for p in pts]
            state_markers(ax, w, aa, states, ex["label"], ("mixed run", "run not locked"), 6)
            xs += [*w]
    ymax = ax.get_ylim()[1]
    for cw, ca in (
        (curves.continuous_wbar, curves.continuous_abar),
        (curves.sampled_wbar, curves.sampled_abar),
    ):
        if cw is not None:
            inside = np.isfinite(cw) & (ca <= ymax)
            xs += [float(np.min(cw[inside])), float(np.max(cw[inside]))] if inside.any() else []
    x = np.asarray(xs, float)
    x = x[np.isfinite(x)]
    pad = 0.04 * (x.max() - x.min())
    ax.set_xlim(x.min() - pad, x.max() + pad)
    ax.set_title("phase diagram: Region I (mixed reality) inside the tongue", fontsize=9)
    legend_below(fig, ncol=2, fontsize=6.5)
    if path is not None:
        return style.save_figure(fig, path, {"figure": "phase diagram"})
    return fig


def plot_criticality(results, path=None, *, metadata=None):
    """l1 along both edges of the tongue against abar (`stability.tongue_criticality`).

    Parameters
    ----------
    results : dict
        label -> CriticalityResult; each is drawn as two curves (lower edge
        solid, upper dashed) with its Bautin points marked.
    path : str or Path, optional
        Where to save (PNG, SVG or PDF by extension).
    metadata : dict, optional
        Provenance embedded in the file.

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    fig = new_figure(6.4, 5.0)
    ax = fig.add_subplot()
    for k, (label, r) in enumerate(results.items()):
        c = FILE_COLORS[k % len(FILE_COLORS)]
        a = np.asarray(r.boundary.abar)
        ax.plot(a, r.low.l1, color=c, lw=1.6, label=f"{label}, lower edge")
        ax.plot(a, r.high.l1, color=c, lw=1.6, ls="--", label=f"{label}, upper edge")
        for b in r.bautin:
            ax.plot([b.abar], [0.0], "o", color=c, ms=5)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel(ABAR_LABEL)
    ax.set_ylabel(r"first Lyapunov coefficient $l_1$ [1/rad$^2$]")
    ax.set_title("l1 < 0: soft onset (supercritical); l1 > 0: hard (subcritical)", fontsize=9)
    ax.grid(alpha=0.3)
    legend_below(fig, ncol=2)
    if path is None:
        return fig
    return style.save_figure(fig, path, metadata)
