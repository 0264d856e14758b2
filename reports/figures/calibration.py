"""The calibration's figure: each free decay with its fitted model, and two fits' residuals."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import style
from .style import FILE_COLORS, legend_below, new_figure

__all__ = ["ode_fit_residuals", "plot_calibration"]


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
        fig = new_figure(8.0, 5.6)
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
    legend_below(fig, ncol=1)
    if path is not None:
        return style.save_figure(fig, path, metadata)
    return fig
