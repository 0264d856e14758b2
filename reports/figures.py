"""All figures of the project, in matplotlib, with one colour per source.

Colours: theory (continuous and sampled, told apart by line style),
simulation and experiment keep the same colour in every figure.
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
    "plot_criticality",
    "COLORS",
    "FIGURE_FORMATS",
    "plot_tongue",
    "plot_run",
    "plot_calibration",
    "plot_sweep",
    "plot_response",
    "plot_phase_diagram",
    "plot_time_series",
    "save_figure",
    "source_of",
]

COLORS = {"theory": "#1f5fa8", "simulation": "#d9731a", "experiment": "#2a9d4b"}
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


def _edge_curve(boundary, tip):
    """One closed-looking curve through low edges, the tip and high edges."""
    a = np.asarray(boundary.abar)
    lo = np.asarray(boundary.wbar_low)
    hi = np.asarray(boundary.wbar_high)
    ok_lo = np.isfinite(lo)
    ok_hi = np.isfinite(hi)
    xs = list(lo[ok_lo][::-1])
    ys = list(a[ok_lo][::-1])
    if tip is not None and tip.abar is not None and np.isfinite(tip.abar) and np.isfinite(tip.wbar):
        xs.append(tip.wbar)
        ys.append(tip.abar)
    xs += list(hi[ok_hi])
    ys += list(a[ok_hi])
    order_lo = len(lo[ok_lo])
    return np.array(xs), np.array(ys), order_lo


def plot_tongue(result, path=None, *, metadata=None, ax=None):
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

    Returns
    -------
    matplotlib.figure.Figure or Path
        The saved path when ``path`` is given.
    """
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6.4, 4.8), constrained_layout=True)
    else:
        fig = ax.figure
    c = COLORS["theory"]
    x, y, _ = _edge_curve(result.continuous, result.continuous_tip)
    ax.plot(x, y, color=c, lw=1.8, ls=":", label="linear theory, continuous (dt = 0)")
    band = result.continuous_band
    if result.sampled is not None:
        xs, ys, _ = _edge_curve(result.sampled, result.tip)
        label = f"linear theory, sampled (dt = {result.request.dt * 1e3:g} ms"
        if result.request.delay_steps:
            label += f", delay {result.request.delay_steps} steps"
        if result.request.velocity != "state":
            label += ", velocity from differences"
        ax.plot(xs, ys, color=c, lw=1.8, ls="-", label=label + ")")
        band = result.band
    if band is not None:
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
                ax.fill_betweenx(
                    a[ok], (edge - sig)[ok], (edge + sig)[ok], color=c, alpha=0.18, lw=0
                )
                drawn_lin = True
            # where linear propagation fails, the [16, 84] percentiles of the
            # Monte-Carlo edges of the same tongue (the JSON's wbar_*_band)
            pct = np.asarray(pct, float)
            mc = np.isfinite(edge) & np.all(np.isfinite(pct), axis=1) & ~valid
            if mc.any():
                ax.fill_betweenx(a[mc], pct[mc, 0], pct[mc, 1], color=c, alpha=0.08, lw=0)
                drawn_mc = True
        if drawn_lin:
            lab = "+-1 sigma (beta, f_r), linear propagation"
            if np.isfinite(band.valid_above_abar):
                lab += f" (valid for abar >= {band.valid_above_abar:.3g})"
            ax.fill_between([], [], color=c, alpha=0.18, label=lab)
        if drawn_mc:
            ax.fill_between(
                [],
                [],
                color=c,
                alpha=0.08,
                label=f"16-84 % of the {band.monte_carlo} tongue's edges (beta, f_r), Monte Carlo",
            )
    ax.plot([0.98], [0.19], "o", color="k", ms=4)
    ax.annotate(
        "Fig. 2 mixed", (0.98, 0.19), textcoords="offset points", xytext=(5, -10), fontsize=8
    )
    ax.plot([0.72], [0.22], "s", color="k", ms=4)
    ax.annotate("Fig. 2 dual", (0.72, 0.22), textcoords="offset points", xytext=(5, 4), fontsize=8)
    r = result.request
    ax.set_xlim(r.wbar_min, min(r.wbar_max, 2.0) if r.wbar_max > 2.0 else r.wbar_max)
    ax.set_ylim(0.0, float(np.max(r.abar)) if np.max(r.abar) > 0 else 1.0)
    ax.set_xlabel(r"frequency ratio $\bar\omega = \omega_v / \omega_r$")
    ax.set_ylabel(r"coupling $\bar a = \sqrt{a_v a_r}$")
    ax.set_title(
        f"Arnold tongue (beta = {r.beta:g} 1/s, f_r = {r.f_r:g} Hz): Region I inside", fontsize=10
    )
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    if own and path is not None:
        return save_figure(fig, path, metadata)
    return fig


def source_of(metadata: dict) -> str:
    """'simulation' for the sim backend, 'experiment' for hardware or an emulator."""
    return "simulation" if metadata.get("backend", "sim") == "sim" else "experiment"


def plot_run(data, path=None, *, ax=None):
    """theta and phi against time, as the paper's Fig. 2.

    Parameters
    ----------
    data : rig.RecordData
        A run record read back (`rig.read_record`).
    path : str or Path, optional
        Save as PNG, SVG or PDF; the record's metadata is embedded.
    ax : matplotlib.axes.Axes, optional

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(7.0, 3.2), constrained_layout=True)
    else:
        fig = ax.figure
    meta = data.metadata
    c = COLORS[source_of(meta)]
    t = data["t_s"]
    ax.plot(t, data["theta_rad"], color=c, lw=1.2, ls="-", label=r"$\theta$ (real)")
    if np.isfinite(data["phi_rad"]).any():
        ax.plot(t, data["phi_rad"], color="0.25", lw=1.0, ls="--", label=r"$\phi$ (virtual)")
    prm = meta.get("parameters", {})
    fs = meta.get("final_state") or {}
    title = meta.get("kind", "run")
    if "wbar" in prm and meta.get("kind") == "run":
        title = (
            f"wbar = {prm['wbar']:g}, abar = {prm['abar']:g}"
            f" ({meta.get('backend', 'sim')}): {fs.get('state') or 'unclassified'}"
        )
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("angle [rad]")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    if own and path is not None:
        return save_figure(fig, path, meta)
    return fig


def plot_calibration(result, path=None, *, metadata=None, ax=None):
    """Each decay with its fitted model (top) and the residuals (bottom).

    Parameters
    ----------
    result : ident.CalibrationResult
    path : str or Path, optional
        Save as PNG, SVG or PDF.
    metadata : dict, optional
    ax : matplotlib.axes.Axes, optional
        Draw the decays and the fit into these axes, without the residual
        panel (then nothing is saved).

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    own = ax is None
    if own:
        fig, (ax, axr) = plt.subplots(
            2, 1, figsize=(7.0, 5.0), sharex=True, constrained_layout=True, height_ratios=(2, 1)
        )
    else:
        fig, axr = ax.figure, None
    c = COLORS["experiment"]
    for k, r in enumerate(result.per_file):
        t = r.prep.t_s
        off = r.offset_rad
        lab = Path(r.source).name
        ax.plot(
            t,
            r.prep.theta_rad - off,
            ".",
            ms=2,
            color=c,
            alpha=0.5,
            label=f"{lab}: data" if k == 0 else None,
        )
        ax.plot(
            t,
            r.fit.smoothed_theta - off,
            "-",
            lw=0.8,
            color=COLORS["theory"],
            label=f"{r.damping_model} model (UKF + RTS)" if k == 0 else None,
        )
        if axr is not None:
            axr.plot(t, r.fit.residuals, "-", lw=0.6, color=c)
    ax.set_ylabel("theta - offset [rad]")
    ax.set_title(
        f"beta = {result.beta:.4g} +- {result.beta_sigma:.2g} 1/s, "
        f"f_r = {result.f_r:.6g} +- {result.f_r_sigma:.2g} Hz",
        fontsize=10,
    )
    ax.legend(fontsize=8, loc="upper right")
    if axr is None:
        ax.set_xlabel("time since release [s]")
    else:
        axr.set_xlabel("time since release [s]")
        axr.set_ylabel("residual [rad]")
    for a in (ax, axr):
        if a is not None:
            a.grid(alpha=0.3)
    if own and path is not None:
        return save_figure(fig, path, metadata)
    return fig


def plot_sweep(ds, path=None, *, continuous=None, sampled=None, edges=None, ax=None):
    """State map of a sweep with the continuous, sampled and simulated boundaries.

    Parameters
    ----------
    ds : xarray.Dataset
        A sweep (`rig.sweep`).
    path : str or Path, optional
    continuous, sampled : stability.TongueBoundary, optional
    edges : list of dict, optional
        The simulated edges to draw (rows with ``abar``, ``wbar_low``, ``wbar_high``, as
        in the sweep's JSON ``boundaries``; refined ones with ``--refine``); default: the
        grid's own edges (`rig.grid_edges`).
    ax : matplotlib.axes.Axes, optional
        Draw into these axes (then nothing is saved).

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    from matplotlib.colors import ListedColormap

    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6.4, 4.8), constrained_layout=True)
    else:
        fig = ax.figure
    w, a = ds["wbar"].values, ds["abar"].values
    st = np.where(ds["state"].values < 0, np.nan, ds["state"].values)
    cmap = ListedColormap(["#f2f2f2", "#f7c99a", "#d9d9d9", "#8c2d04"])
    if w.size > 1 and a.size > 1:
        ax.pcolormesh(w, a, st, cmap=cmap, vmin=-0.5, vmax=3.5, shading="nearest")
    c = COLORS["theory"]
    for b, ls, lab in (
        (continuous, ":", "linear theory, continuous"),
        (sampled, "-", "linear theory, sampled"),
    ):
        if b is not None:
            ax.plot(b.wbar_low, b.abar, ls, color=c, label=lab)
            ax.plot(b.wbar_high, b.abar, ls, color=c)
    if edges is None:
        from rig import grid_edges

        edges = grid_edges(ds)
    ea = [r["abar"] for r in edges]
    lo = [r["wbar_low"] if r["wbar_low"] is not None else np.nan for r in edges]
    hi = [r["wbar_high"] if r["wbar_high"] is not None else np.nan for r in edges]
    s = COLORS["simulation"]
    ax.plot(lo, ea, "--", color=s, lw=1.6, label="simulation (mixed edge)")
    ax.plot(hi, ea, "--", color=s, lw=1.6)
    ax.set_xlabel(r"frequency ratio $\bar\omega$")
    ax.set_ylabel(r"coupling $\bar a$")
    ax.set_title("sweep: mixed (orange), undetermined (grey), runaway (brown)", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    if own and path is not None:
        return save_figure(fig, path, dict(ds.attrs))
    return fig


def _state_markers(ax, x, y, states, label, names, ms) -> None:
    """Experimental points: filled where mixed, open where not locked."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    mixed = np.array([s == "mixed" for s in states], bool)
    e = COLORS["experiment"]
    ax.plot(x[mixed], y[mixed], "o", color=e, ms=ms, label=f"{label} ({names[0]})")
    ax.plot(x[~mixed], y[~mixed], "o", mfc="white", color=e, ms=ms, label=f"{label} ({names[1]})")


def _over_the_top(ax, w, top, color, label) -> None:
    """Runs that went over the top (X > pi), marked at the top of the axes."""
    if len(w):
        ax.plot(w, np.full(len(w), top), "x", color=color, ms=6, label=label)


def plot_response(curve, path=None, *, experiment=(), ax=None):
    """X(wbar) up and down at fixed abar (the paper's Fig. 4).

    Parameters
    ----------
    curve : rig.ResponseCurve
        The simulated curve.
    path : str or Path, optional
    experiment : sequence of dict
        Experimental points: {"label", "wbar", "X", "state"} (lists), drawn
        filled where mixed and open where at rest.
    ax : matplotlib.axes.Axes, optional
        Draw into these axes (then nothing is saved).

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(10.0, 4.0), constrained_layout=True)
    else:
        fig = ax.figure
    # a run that went over the top (state runaway, X > pi) is marked at the top of the
    # axes, which ends at pi: the locked branch stays readable
    top = np.pi
    c = COLORS["simulation"]
    for k, ls, mk in (("up", "-", "^"), ("down", "--", "v")):
        d = getattr(curve, k)
        if d is None:
            continue
        x = np.array([np.nan if v is None else v for v in d["X"]], float)
        over = np.array([s == "runaway" for s in d["state"]], bool)
        w = np.asarray(d["wbar"], float)
        ax.plot(
            w,
            np.where(over, np.nan, x),
            ls,
            marker=mk,
            ms=3,
            color=c,
            label=f"simulation, sweep {k}",
        )
        _over_the_top(ax, w[over], top, c, f"simulation, sweep {k}: over the top")
    e = COLORS["experiment"]
    for d in experiment:
        w = np.asarray(d["wbar"], float)
        x = np.array([np.nan if v is None else v for v in d["X"]], float)
        over = np.array([s == "runaway" for s in d["state"]], bool)
        ax.plot(w, np.where(over, np.nan, x), "-", color=e, lw=0.8, alpha=0.6)
        keep = ~over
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
    ax.set_ylim(-0.05 * top, 1.05 * top)
    ax.set_xlabel(r"frequency ratio $\bar\omega$")
    ax.set_ylabel("X = max |theta|, t >= 25 s [rad]")
    ax.set_title(f"response curve at abar = {curve.abar:g}", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    if own and path is not None:
        return save_figure(fig, path, {"abar": curve.abar, "kick_rad": curve.kick_rad})
    return fig


def plot_phase_diagram(theory, path=None, *, simulation=None, experiments=(), calibrated=None):
    """The phase diagram (the paper's Fig. 3): theory, simulation and experiment.

    Parameters
    ----------
    theory : stability.TongueResult
        Continuous and sampled linear theory with the band.
    path : str or Path, optional
    simulation : list of dict, optional
        Simulated edges, rows {"abar", "wbar_low", "wbar_high"} (None where undefined).
    experiments : sequence of dict
        {"label", "edges": rows as ``simulation`` or None, "points": list of
        (wbar, abar, state)} per experimental input.
    calibrated : list of dict, optional
        Rows of the sampled theory at the calibrated pendulum and the rig's
        delay, on the experiment's wbar axis (report.json's
        ``theory_calibrated["boundaries"]``), drawn dash-dotted.

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    fig, ax = plt.subplots(figsize=(10.0, 5.2), constrained_layout=True)
    plot_tongue(theory, ax=ax)

    def edges(rows):
        a = np.array([r["abar"] for r in rows], float)
        lo = np.array([np.nan if r["wbar_low"] is None else r["wbar_low"] for r in rows])
        hi = np.array([np.nan if r["wbar_high"] is None else r["wbar_high"] for r in rows])
        return a, lo, hi

    if simulation:
        a, lo, hi = edges(simulation)
        s = COLORS["simulation"]
        ax.plot(lo, a, "--", marker=".", ms=4, color=s, lw=1.4, label="simulation (batch engine)")
        ax.plot(hi, a, "--", marker=".", ms=4, color=s, lw=1.4)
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
            ax.plot(lo, a, mk, color=e, ms=5, label=ex["label"] + " (edges)")
            ax.plot(hi, a, mk, color=e, ms=5)
        pts = ex.get("points") or []
        if pts:
            w = np.array([p[0] for p in pts], float)
            aa = np.array([p[1] for p in pts], float)
            states = [p[2] for p in pts]
            _state_markers(ax, w, aa, states, ex["label"], ("mixed runs", "runs not locked"), 6)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    if path is not None:
        return save_figure(fig, path, {"figure": "phase diagram"})
    return fig


def plot_time_series(panels, path=None):
    """theta and phi against time at a mixed and a dual point (the paper's Fig. 2).

    Parameters
    ----------
    panels : sequence of dict
        {"title", "simulation": rig.RecordData, "experiment": rig.RecordData
        or None, "experiment_label": str}, one panel each.
    path : str or Path, optional

    Returns
    -------
    matplotlib.figure.Figure or Path
    """
    n = len(panels)
    fig, axes = plt.subplots(n, 1, figsize=(7.0, 2.6 * n), constrained_layout=True, squeeze=False)
    for ax, pnl in zip(axes[:, 0], panels, strict=True):
        for key, color in (
            ("simulation", COLORS["simulation"]),
            ("experiment", COLORS["experiment"]),
        ):
            d = pnl.get(key)
            if d is None:
                continue
            lab = "simulation" if key == "simulation" else pnl.get("experiment_label", key)
            ax.plot(d["t_s"], d["theta_rad"], "-", color=color, lw=1.1, label=lab + r": $\theta$")
            if np.isfinite(d["phi_rad"]).any():
                ax.plot(d["t_s"], d["phi_rad"], ":", color=color, lw=1.0, label=lab + r": $\phi$")
        ax.set_title(pnl["title"], fontsize=10)
        ax.set_ylabel("angle [rad]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=2)
    axes[-1, 0].set_xlabel("time t [s]")
    if path is not None:
        return save_figure(fig, path, {"figure": "time series"})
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
    fig, ax = plt.subplots(figsize=(6.4, 4.4), constrained_layout=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (label, r) in enumerate(results.items()):
        c = colors[k % len(colors)]
        a = np.asarray(r.boundary.abar)
        ax.plot(a, r.low.l1, color=c, lw=1.6, label=f"{label}, lower edge")
        ax.plot(a, r.high.l1, color=c, lw=1.6, ls="--", label=f"{label}, upper edge")
        for b in r.bautin:
            ax.plot([b.abar], [0.0], "o", color=c, ms=5)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel(r"coupling $\bar a$")
    ax.set_ylabel(r"first Lyapunov coefficient $l_1$ [1/rad$^2$]")
    ax.set_title("l1 < 0: soft onset (supercritical); l1 > 0: hard (subcritical)", fontsize=10)
    ax.legend(fontsize=7, loc="lower left")
    if path is None:
        return fig
    return save_figure(fig, path, metadata)
