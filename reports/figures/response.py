"""Response curves X(wbar) at fixed abar, up and down (the paper's Fig. 4), and the
theory's edges at that abar (`theory_edges_at`).
"""

from __future__ import annotations

import numpy as np

from .style import COLORS, WBAR_LABEL, finish, finite, own_axes, state_markers

__all__ = ["theory_edges_at", "plot_response", "MIN_LINE_POINTS"]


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
    fig, ax, own = own_axes(ax, 8.0, 4.4)
    # a run that went over the top (state runaway, X > pi) is marked at the top of the
    # axes, which ends at pi: the locked branch stays readable
    top = np.pi
    c = COLORS["simulation"]
    grid = None
    for k, ls, mk, fill in (("up", "-", "^", c), ("down", "--", "v", "none")):
        d = getattr(curve, k)
        if d is None:
            continue
        x = finite(d["X"])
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
        x = finite(d["X"])
        over = np.array([s == "runaway" for s in d["state"]], bool)
        keep = ~over
        y = np.where(over, np.nan, x)
        grid_e = d.get("grid") if d.get("grid") is not None else w
        if len(grid_e) >= MIN_LINE_POINTS:  # a few separate runs: points, no line
            ax.plot(*_break_gaps(w, y, grid_e), "-", color=e, lw=0.7, alpha=0.6)
        state_markers(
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
    return finish(fig, ax, own, path, {"abar": curve.abar, "kick_rad": curve.kick_rad}, ncol=3)


def _over_the_top(ax, w, top, color, label) -> None:
    """Runs that went over the top (X > pi), marked at the top of the axes."""
    if len(w):
        ax.plot(w, np.full(len(w), top), "x", color=color, ms=6, ls="none", label=label)
