"""All figures of the project, in matplotlib, with one colour per source.

Colours (Okabe and Ito's colour-blind-safe palette): theory (continuous and
sampled, told apart by line style), simulation and experiment keep the same
colour in every figure; the states of a sweep have a palette of their own
in which no two states share a hue. Legends sit outside the axes (below
them, or beside them), so that they never cover data; every axis label
carries its unit ("dimensionless" for wbar, abar). A figure is drawn once
and saved as PNG and SVG from the same drawing (`save_figure`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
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
    "TheoryCurves",
    "theory_curves",
    "theory_edges_at",
    "edge_brackets",
    "envelope",
    "ode_fit_residuals",
    "ZOOM_S",
    "plot_tongue",
    "plot_run",
    "plot_calibration",
    "plot_sweep",
    "plot_response",
    "plot_phase_diagram",
    "plot_time_series",
    "plot_criticality",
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


def _new_figure(width_in: float, height_in: float):
    """A figure with constrained layout (room is made for legends outside the axes)."""
    return plt.figure(figsize=(width_in, height_in), layout="constrained")


def _legend_below(fig, handles=None, labels=None, *, ncol: int = 2, fontsize: float = 7):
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


def _finite(x) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in x], float)


# -- the tongue -------------------------------------------------------------------------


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
    own = ax is None
    if own:
        fig = _new_figure(6.4, 5.2)
        ax = fig.add_subplot()
    else:
        fig = ax.figure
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
            _legend_below(fig, ncol=2)
        else:
            ax.legend(fontsize=7, loc="best")
    if own and path is not None:
        return save_figure(fig, path, metadata)
    return fig


def source_of(metadata: dict) -> str:
    """'simulation' for the sim backend, 'experiment' for hardware or an emulator."""
    return "simulation" if metadata.get("backend", "sim") == "sim" else "experiment"


# -- time series --------------------------------------------------------------------------


def envelope(t_s, x, window_s: float):
    """The running extremes of a signal over consecutive windows.

    Parameters
    ----------
    t_s : ndarray
        Sample times [s], increasing.
    x : ndarray
        The signal (NaN where missing).
    window_s : float
        Window length [s] (about a period of the oscillation).

    Returns
    -------
    t_mid, lo, hi : ndarray
        Window centres [s], minimum and maximum of ``x`` in each window.
    """
    t = np.asarray(t_s, float)
    x = np.asarray(x, float)
    if t.size == 0:
        return t, t, t
    k = np.floor((t - t[0]) / max(window_s, 1e-9)).astype(int)
    n = int(k[-1]) + 1
    lo = np.full(n, np.nan)
    hi = np.full(n, np.nan)
    ok = np.isfinite(x)
    np.fmin.at(lo, k[ok], x[ok])
    np.fmax.at(hi, k[ok], x[ok])
    mid = t[0] + (np.arange(n) + 0.5) * window_s
    return np.minimum(mid, t[-1]), lo, hi


#: Length of the zoom on the end of a run [s].
ZOOM_S = 5.0


def _series_row(ax_full, ax_zoom, sources, f_r_hz: float, zoom_s: float = ZOOM_S) -> None:
    """One run (or a simulation and an experiment at one point): envelope and zoom.

    ``sources``: (label, RecordData, colour) each. Left: the full run as the
    envelope of theta (filled) and phi (outline) per period; right: the last
    ``zoom_s`` seconds, where the phase of theta and phi can be read.
    """
    period = 1.0 / f_r_hz if f_r_hz and f_r_hz > 0 else 1.0
    t_end = 0.0
    for label, d, color in sources:
        t = d["t_s"]
        if t.size == 0:
            continue
        t_end = max(t_end, float(t[-1]))
        tm, lo, hi = envelope(t, d["theta_rad"], period)
        ax_full.fill_between(tm, lo, hi, color=color, alpha=0.12, lw=0)
        ax_full.plot(
            tm, hi, "-", color=color, lw=1.0, label=f"{label}: " + r"$\theta$ envelope per period"
        )
        ax_full.plot(tm, lo, "-", color=color, lw=1.0)
        has_phi = np.isfinite(d["phi_rad"]).any()
        if has_phi:
            tm, lo, hi = envelope(t, d["phi_rad"], period)
            ax_full.plot(
                tm,
                hi,
                "--",
                color=color,
                lw=0.8,
                label=f"{label}: " + r"$\phi$ envelope per period",
            )
            ax_full.plot(tm, lo, "--", color=color, lw=0.8)
        z = t >= t[-1] - zoom_s
        ax_zoom.plot(
            t[z],
            d["theta_rad"][z],
            "-",
            color=color,
            lw=1.1,
            label=f"{label}: " + r"$\theta$ (real)",
        )
        if has_phi:
            ax_zoom.plot(
                t[z],
                d["phi_rad"][z],
                "--",
                color=color,
                lw=1.0,
                label=f"{label}: " + r"$\phi$ (virtual)",
            )
    ax_full.set_xlabel("time t [s]")
    ax_full.set_ylabel("angle [rad]")
    ax_full.set_title("whole run", fontsize=8)
    ax_zoom.set_xlabel("time t [s]")
    ax_zoom.set_title(f"last {zoom_s:g} s", fontsize=8)
    if t_end > zoom_s:
        ax_zoom.set_xlim(t_end - zoom_s, t_end)
    for a in (ax_full, ax_zoom):
        a.grid(alpha=0.3)


def plot_run(data, path=None, *, ax=None):
    """theta and phi against time, as the paper's Fig. 2: the whole run and its end.

    Parameters
    ----------
    data : rig.RecordData
        A run record read back (`rig.read_record`).
    path : str or Path, optional
        Save as PNG, SVG or PDF; the record's metadata is embedded.
    ax : matplotlib.axes.Axes or pair of them, optional
        Draw into existing axes (one axes: the whole run only).

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    meta = data.metadata
    prm = meta.get("parameters", {})
    source = source_of(meta)
    label = f"{source} ({meta.get('backend', 'sim')})"
    if ax is None:
        fig = _new_figure(8.0, 3.4)
        ax_full, ax_zoom = fig.subplots(1, 2, width_ratios=(1.6, 1.0))
    elif isinstance(ax, tuple | list):
        ax_full, ax_zoom = ax
        fig = ax_full.figure
    else:
        fig = ax.figure
        ax_full, ax_zoom = ax, None
    if ax_zoom is None:
        c = COLORS[source]
        ax_full.plot(data["t_s"], data["theta_rad"], color=c, lw=1.0, label=r"$\theta$ (real)")
        if np.isfinite(data["phi_rad"]).any():
            ax_full.plot(
                data["t_s"], data["phi_rad"], "--", color="0.3", lw=0.9, label=r"$\phi$ (virtual)"
            )
        ax_full.set_xlabel("time t [s]")
        ax_full.set_ylabel("angle [rad]")
        ax_full.legend(fontsize=7, loc="best")
        return fig
    _series_row(ax_full, ax_zoom, [(label, data, COLORS[source])], prm.get("f_r", 1.0))
    fs = meta.get("final_state") or {}
    title = meta.get("kind", "run")
    if "wbar" in prm and meta.get("kind") == "run":
        title = (
            f"wbar = {prm['wbar']:g}, abar = {prm['abar']:g} ({meta.get('backend', 'sim')}):"
            f" {fs.get('state') or 'unclassified'}"
        )
    fig.suptitle(title, fontsize=9)
    _legend_below(fig, ncol=2)
    if path is not None:
        return save_figure(fig, path, meta)
    return fig


def plot_time_series(panels, path=None):
    """theta and phi against time at a mixed and a dual point (the paper's Fig. 2).

    Each point is one row: the whole run as its envelope (left) and the last
    `ZOOM_S` seconds (right), simulation and experiment in their colours,
    theta solid and phi dashed.

    Parameters
    ----------
    panels : sequence of dict
        {"title", "simulation": rig.RecordData, "experiment": rig.RecordData
        or None, "experiment_label": str}, one row each.
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    n = len(panels)
    fig = _new_figure(8.0, 2.5 * n + 0.8)
    axes = fig.subplots(n, 2, squeeze=False, width_ratios=(1.6, 1.0))
    for (ax_full, ax_zoom), pnl in zip(axes, panels, strict=True):
        srcs = []
        f_r = 1.0
        for key in ("simulation", "experiment"):
            d = pnl.get(key)
            if d is None:
                continue
            f_r = d.metadata.get("parameters", {}).get("f_r", f_r)
            lab = "simulation" if key == "simulation" else "experiment"
            srcs.append((lab, d, COLORS[key]))
        _series_row(ax_full, ax_zoom, srcs, f_r)
        ax_full.set_title(pnl["title"], fontsize=8)
    labels = [p.get("experiment_label") for p in panels if p.get("experiment_label")]
    _legend_below(fig, ncol=4)
    if labels:
        fig.suptitle("experiment = " + labels[0], fontsize=7)
    if path is not None:
        return save_figure(fig, path, {"figure": "time series"})
    return fig


# -- calibration ----------------------------------------------------------------------------


def ode_fit_residuals(fit_result):
    """Residuals of the independent ODE least-squares fit of one recording.

    The fit (`ident.ode_least_squares`, one of the cross-checks) states its
    initial state, beta, f_r, offset and damping coefficient; its solution
    (`ident.simulate_decay`) minus the data is the residual.

    Parameters
    ----------
    fit_result : ident.FitResult

    Returns
    -------
    ndarray or None
        Data minus model [rad] (the smoother's sign), on ``fit_result.prep.t_s``; None when the
        recording has no such cross-check.
    """
    from ident import simulate_decay

    chk = next((c for c in fit_result.cross_checks if c.get("method") == "ode_least_squares"), None)
    if chk is None or chk.get("theta0_rad") is None or chk.get("f_r") is None:
        return None
    c = chk.get("c") or 0.0
    model = chk.get("model", "linear")
    t, y = fit_result.prep.t_s, fit_result.prep.theta_rad
    th = simulate_decay(
        t,
        chk["theta0_rad"],
        chk["omega_dot0_rad_s"],
        chk["beta"],
        2.0 * np.pi * chk["f_r"],
        c if model == "quadratic" else 0.0,
        c if model == "coulomb" else 0.0,
    )
    return y - (th + chk["offset_rad"])


def plot_calibration(result, path=None, *, metadata=None, ax=None):
    """Each decay with its fitted model (top), the residuals of two fits (bottom).

    One colour per recording; the legend names each file's chosen damping
    model and its beta and f_r; the title gives the combined values and how
    they combine. Bottom left: residuals of the UKF + RTS smoother (which
    tracks the data by construction); bottom right: residuals of the
    independent least-squares fit of the ODE's solution.

    Parameters
    ----------
    result : ident.CalibrationResult
    path : str or Path, optional
        Save as PNG, SVG or PDF.
    metadata : dict, optional
    ax : matplotlib.axes.Axes, optional
        Draw the decays and their fits into these axes, without the residual
        panels (then nothing is saved).

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    own = ax is None
    if own:
        fig = _new_figure(8.0, 5.6)
        gs = fig.add_gridspec(2, 2, height_ratios=(2.0, 1.0))
        ax = fig.add_subplot(gs[0, :])
        ax_s = fig.add_subplot(gs[1, 0])
        ax_o = fig.add_subplot(gs[1, 1], sharey=ax_s)
    else:
        fig, ax_s, ax_o = ax.figure, None, None
    ode_any = False
    for k, r in enumerate(result.per_file):
        col = FILE_COLORS[k % len(FILE_COLORS)]
        t = r.prep.t_s
        off = r.offset_rad
        name = Path(r.source).name
        ax.plot(t, r.prep.theta_rad - off, ".", ms=1.5, color=col, alpha=0.35)
        ax.plot(
            t,
            r.fit.smoothed_theta - off,
            "-",
            lw=0.7,
            color=col,
            label=f"{name}: {r.damping_model} damping, beta = {r.beta:.4g} 1/s, "
            f"f_r = {r.f_r:.6g} Hz",
        )
        if not own:
            continue
        ax_s.plot(t, r.fit.residuals, "-", lw=0.5, color=col)
        res = ode_fit_residuals(r)
        if res is not None:
            ax_o.plot(t, res, "-", lw=0.5, color=col)
            ode_any = True
    if own and not ode_any:
        ax_o.text(
            0.5,
            0.5,
            "no ODE fit among the cross-checks",
            ha="center",
            va="center",
            transform=ax_o.transAxes,
            fontsize=7,
        )
    ax.plot([], [], ".", color="0.4", label="data (dots), UKF + RTS smoother (lines)")
    per = result.per_file
    n = len(per)
    if n == 1:
        head = "calibration"
    else:
        head = (
            f"combined over {n} files (inverse-variance weighted mean, run-to-run scatter "
            f"added; damping models: {', '.join(sorted({f.damping_model for f in per}))})"
        )
    ax.set_title(
        f"{head}: beta = {result.beta:.4g} +- {result.beta_sigma:.2g} 1/s, "
        f"f_r = {result.f_r:.6g} +- {result.f_r_sigma:.2g} Hz",
        fontsize=8,
    )
    ax.set_ylabel(r"$\theta$ - offset [rad]")
    ax.set_xlabel("time since release [s]")
    ax.grid(alpha=0.3)
    if not own:
        ax.legend(fontsize=7, loc="best")
        return fig
    ax_s.set_title("residual of the UKF + RTS smoother", fontsize=8)
    ax_o.set_title("residual of the ODE least-squares fit", fontsize=8)
    ax_s.set_ylabel("data - model [rad]")
    for a in (ax_s, ax_o):
        a.set_xlabel("time since release [s]")
    for a in (ax_s, ax_o):
        a.grid(alpha=0.3)
    _legend_below(fig, ncol=1)
    if path is not None:
        return save_figure(fig, path, metadata)
    return fig


# -- sweeps -----------------------------------------------------------------------------------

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

    own = ax is None
    if own:
        fig = _new_figure(6.4, 5.4)
        ax = fig.add_subplot()
    else:
        fig = ax.figure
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
    if not own:
        ax.legend(handles + h, [p.get_label() for p in handles] + lab, fontsize=7, loc="best")
        return fig
    _legend_below(fig, handles + h, [p.get_label() for p in handles] + lab, ncol=2)
    if path is not None:
        return save_figure(fig, path, dict(ds.attrs))
    return fig


# -- response curves ---------------------------------------------------------------------------


def theory_edges_at(abar: float, beta: float, f_r: float, dt: float, delay_steps: int = 0) -> dict:
    """The continuous and sampled theory's edges at one coupling.

    Parameters
    ----------
    abar : float
        Coupling (dimensionless).
    beta, f_r, dt : float
        [1/s], [Hz], [s].
    delay_steps : int

    Returns
    -------
    dict
        {"continuous": (low, high), "sampled": (low, high)} (NaN where no edge).
    """
    from stability import critical_wbar, sampled_boundaries

    c = critical_wbar([abar], beta, f_r)
    s = sampled_boundaries([abar], beta, f_r, dt, delay_steps=delay_steps)
    return {
        "continuous": (float(c.wbar_low[0]), float(c.wbar_high[0])),
        "sampled": (float(s.wbar_low[0]), float(s.wbar_high[0])),
    }


def _break_gaps(w, y, grid=None):
    """Insert NaN between consecutive points that are not neighbours on the grid.

    ``grid``: every wbar of the line (default: the points' own, sorted);
    points k and k+1 are neighbours when no grid point lies between them.
    Returns the arrays to plot, a line drawn only between neighbours.
    """
    w = np.asarray(w, float)
    y = np.asarray(y, float)
    if w.size < 2:
        return w, y
    g = np.unique(np.asarray(w if grid is None else grid, float))
    pos = np.searchsorted(g, w)
    pos = np.clip(pos, 0, g.size - 1)
    ok = np.isfinite(y)
    xs, ys = [w[0]], [y[0]]
    for k in range(1, w.size):
        neighbours = abs(int(pos[k]) - int(pos[k - 1])) == 1 and ok[k] and ok[k - 1]
        if not neighbours:
            xs.append(np.nan)
            ys.append(np.nan)
        xs.append(w[k])
        ys.append(y[k])
    return np.array(xs), np.array(ys)


#: Fewest grid points of an experimental line whose neighbours are joined by a line.
MIN_LINE_POINTS = 5


def plot_response(curve, path=None, *, experiment=(), theory=None, ax=None):
    """X(wbar) up and down at fixed abar (the paper's Fig. 4).

    A line joins only neighbouring points of the grid; sweep up is a solid
    line with filled upward triangles, sweep down a dashed line with open
    downward triangles; the theory's edges at this abar are vertical lines.

    Parameters
    ----------
    curve : rig.ResponseCurve
        The simulated curve.
    path : str or Path, optional
    experiment : sequence of dict
        Experimental points: {"label", "wbar", "X", "state"} (lists), drawn
        filled where mixed and open where at rest.
    theory : dict, optional
        {"continuous": (low, high), "sampled": (low, high)}, as
        `theory_edges_at` returns.
    ax : matplotlib.axes.Axes, optional
        Draw into these axes (then nothing is saved).

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    own = ax is None
    if own:
        fig = _new_figure(8.0, 4.4)
        ax = fig.add_subplot()
    else:
        fig = ax.figure
    # a run that went over the top (state runaway, X > pi) is marked at the top of the
    # axes, which ends at pi: the locked branch stays readable
    top = np.pi
    c = COLORS["simulation"]
    grid = None
    for k, ls, mk, fill in (("up", "-", "^", c), ("down", "--", "v", "none")):
        d = getattr(curve, k)
        if d is None:
            continue
        x = _finite(d["X"])
        over = np.array([s == "runaway" for s in d["state"]], bool)
        w = np.asarray(d["wbar"], float)
        grid = w if grid is None else grid
        y = np.where(over, np.nan, x)
        ax.plot(*_break_gaps(w, y), ls, color=c, lw=1.0)
        ax.plot(w, y, mk, ms=3.5, color=c, mfc=fill, ls="none")
        ax.plot([], [], ls, marker=mk, ms=3.5, color=c, mfc=fill, label=f"simulation, sweep {k}")
        _over_the_top(ax, w[over], top, c, f"simulation, sweep {k}: over the top")
    e = COLORS["experiment"]
    for d in experiment:
        w = np.asarray(d["wbar"], float)
        x = _finite(d["X"])
        over = np.array([s == "runaway" for s in d["state"]], bool)
        keep = ~over
        y = np.where(over, np.nan, x)
        grid_e = d.get("grid") if d.get("grid") is not None else w
        if len(grid_e) >= MIN_LINE_POINTS:  # a few separate runs: points, no line
            ax.plot(*_break_gaps(w, y, grid_e), "-", color=e, lw=0.7, alpha=0.6)
        _state_markers(
            ax,
            w[keep],
            x[keep],
            [s for s, k in zip(d["state"], keep, strict=True) if k],
            d["label"],
            ("mixed", "not locked"),
            5,
        )
        _over_the_top(ax, w[over], top, e, d["label"] + " (over the top)")
    if theory:
        t = COLORS["theory"]
        for key, ls in (("continuous", ":"), ("sampled", "-")):
            lo, hi = theory.get(key, (np.nan, np.nan))
            xs = [v for v in (lo, hi) if v is not None and np.isfinite(v)]
            for j, v in enumerate(xs):
                ax.axvline(
                    v,
                    color=t,
                    ls=ls,
                    lw=1.0,
                    label=f"linear theory edge, {key}" if j == 0 else None,
                )
    ax.set_ylim(-0.05 * top, 1.05 * top)
    ax.set_xlabel(WBAR_LABEL)
    ax.set_ylabel(r"X = max $|\theta|$, t >= 25 s [rad]")
    ax.set_title(f"response curve at abar = {curve.abar:g}", fontsize=9)
    ax.grid(alpha=0.3)
    if not own:
        ax.legend(fontsize=7, loc="best")
        return fig
    _legend_below(fig, ncol=3)
    if path is not None:
        return save_figure(fig, path, {"abar": curve.abar, "kick_rad": curve.kick_rad})
    return fig


def _state_markers(ax, x, y, states, label, names, ms) -> None:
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


def _over_the_top(ax, w, top, color, label) -> None:
    """Runs that went over the top (X > pi), marked at the top of the axes."""
    if len(w):
        ax.plot(w, np.full(len(w), top), "x", color=color, ms=6, ls="none", label=label)


# -- the phase diagram -------------------------------------------------------------------------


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
    fig = _new_figure(7.0, 6.2)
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
            _state_markers(ax, w, aa, states, ex["label"], ("mixed run", "run not locked"), 6)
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
    _legend_below(fig, ncol=2, fontsize=6.5)
    if path is not None:
        return save_figure(fig, path, {"figure": "phase diagram"})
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
    fig = _new_figure(6.4, 5.0)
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
    _legend_below(fig, ncol=2)
    if path is None:
        return fig
    return save_figure(fig, path, metadata)
