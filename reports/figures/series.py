"""Time series: theta and phi against time, a run (`plot_run`) and the paper's Fig. 2 points.

Each row shows the whole run as its envelope (`envelope`: extremes per
period of the real pendulum) and the last `ZOOM_S` seconds, where the
phase of the two pendula can be read.
"""

from __future__ import annotations

import numpy as np

from . import style
from .style import COLORS, legend_below, new_figure, source_of

__all__ = ["envelope", "ZOOM_S", "plot_run", "plot_time_series"]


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
        fig = new_figure(8.0, 3.4)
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
    legend_below(fig, ncol=2)
    if path is not None:
        return style.save_figure(fig, path, meta)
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
    fig = new_figure(8.0, 2.5 * n + 0.8)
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
    legend_below(fig, ncol=4)
    if labels:
        fig.suptitle("experiment = " + labels[0], fontsize=7)
    if path is not None:
        return style.save_figure(fig, path, {"figure": "time series"})
    return fig
