"""System identification from the tongue: f_r, beta, a_r and the latency from where runs lock.

The experimenter sets omega_v = wbar 2 pi f_nom with the nominal f_r they
believe in, the virtual damping beta_nom and a nominal lever a_r; the real
pendulum's true f_r, beta, a_r (a multiple ``s`` of the nominal) and the
actuator latency in whole samples are unknown. On the true axes a run at the
nominal (wbar, abar) sits at

    wbar_true = wbar f_nom / f_r,        abar_true = abar sqrt(s),

(omega_v is fixed by the experimenter, omega_r is the pendulum's; abar^2 =
a_v a_r and only a_r is the lever's), and the sampled-data edges of the
rig's own step (`stability.sampled_edges_many`, rho(M) = 1 of the loop
Jacobian) at (beta_v = beta_nom, beta_r = beta, f_r, delay) say whether it is
inside the tongue (the rest state unstable: a mixed or runaway run) or
outside (a dual run).

Likelihood (a probit link with a lapse rate eps, the edge width w estimated
with the rest)::

    p_in = eps + (1 - 2 eps) Phi(d / w),
    d = min(wbar_true - wbar_low, wbar_high - wbar_true)   (> 0 inside),

mixed and runaway runs contribute ln p_lab, dual runs ln(1 - p_lab), with
p_lab the same link at d + delta (the labels' boundary lies delta outside the
edge: just outside it a run decays so slowly that it ends "mixed"); an
undetermined run (its growth rate g significantly nonzero at the end) is
never used as a state: with q = Phi(g / se_g), the probability that its
growth rate is positive, it contributes ln(q p_in + (1 - q)(1 - p_in)). Rows
with no tongue at abar_true (below the tip) have p_in = eps.

The estimate maximises the likelihood over u = (f_r / f_nom - 1, ln(beta /
beta_nom), ln s, ln w) for each delay 0..delay_max (a grid over f_r and beta
for the start, then Nelder-Mead), the delay chosen by likelihood; its
covariance is the Laplace approximation, the inverse of the numerical Hessian
of the negative log likelihood in u (a central-difference stencil evaluated
as one batch of parameter sets), carried to the physical parameters by the
Jacobian of the transformation.

Reference: V. Gintautas and A. W. Hubler, Phys. Rev. E 75, 057201 (2007),
eqs. (1)-(3) and the closing remark on identification from the tongue.

This module holds the fit (`fit_tongue`); the data and the result
(`TongueData`, `TongueFit`) are `ident.tongue_data`'s, the likelihood
(`tongue_log_likelihood`) `ident.tongue_model`'s (both still importable
from here), the likelihood's ridge (its scan and profile) `ident.tongue_ridge`'s.
"""

from __future__ import annotations

import math

import numpy as np

from stability.states import STATES

from ._newton import _newton
from .tongue_data import _W_MAX, TongueData, TongueFit
from .tongue_model import (  # noqa: F401  (the model's names, importable from here as before)
    EVIDENCE,
    GROWTH_MODEL_REL,
    GROWTH_MODEL_SE,
    SATURATED_RAD,
    _inside,
    _Model,
    _sides,
    tongue_log_likelihood,
)
from .tongue_ridge import _profile_sigmas, _ridge_scan

__all__ = [
    "STATES",
    "fit_tongue",
]


def fit_tongue(
    data: TongueData,
    *,
    delay_max: int = 2,
    fit_a_r_scale: bool = False,
    lapse: float = 1e-3,
    f_r_range: float = 0.05,
    wbar_max: float = 3.0,
    edge_width_min: float | None = None,
    fit_label_offset: bool = False,
    start: dict | None = None,
    evidence: str = "labels",
    refit=None,
    plausible: tuple | None = None,
    polish: bool = True,
) -> TongueFit:
    """Maximum-likelihood f_r, beta, a_r scale, edge width and delay from coupled runs.

    Parameters
    ----------
    data : TongueData
    delay_max : int
        Delays 0..delay_max [loop steps] are tried; the most likely is kept.
    fit_a_r_scale : bool
        Estimate the lever's a_r over its nominal value (default: fixed at
        1, sigma 0). On runs near two or three rows of the edges the scale is
        nearly degenerate with beta and f_r (a larger a_r widens the tongue
        as a smaller beta does): estimate it only from runs that also cover
        the tip region and several rows.
    lapse : float
        Lapse rate eps of the probit link (0 <= eps < 0.5).
    f_r_range : float
        Relative half range of the starting grid in f_r around the nominal.
    wbar_max : float
        Upper end of the edges searched.
    fit_label_offset : bool
        Estimate the offset delta [nominal wbar] by which the mixed/dual
        labels' boundary lies outside the edge (a run just outside decays so
        slowly that the classifier calls it mixed); the growth-rate signs of
        undetermined runs fix the edge itself.
    edge_width_min : float, optional
        Floor of the edge width in wbar. Default: half the median wbar step
        between neighbouring runs of a row on opposite sides of the edge.
        Runs classified without noise are separated exactly by the edge,
        and their likelihood is flat between the two runs that bracket it:
        it has no curvature for the Laplace approximation, and the width's
        maximum would be 0. The floor turns the bracket into a curvature of
        its size (a uniform bracket of length L has standard deviation
        L / sqrt(12), a probit of width L/2 one of about the same size).
    evidence : {"labels", "growth"}
        What mixed runs count for. "labels": their label (inside);
        "growth": mixed and undetermined runs with a growth rate and its
        SE, and X below `SATURATED_RAD` (a locked run grown to its limit
        cycle keeps its label), enter by the growth rate itself, a Gaussian
        about the rest state's growth rate ln(rho(M)) / dt at the run's true
        point (variance se^2 + `GROWTH_MODEL_SE`^2 + (`GROWTH_MODEL_REL`
        times the predicted rate)^2, mixed with the lapse
        rate over 1 1/s); dual and runaway runs and the saturated ones by
        their labels. Runs started near rest
        (a small phi0) measure the rest state's own growth rate, whose sign
        says the side of the edge (rho(M) > 1 inside) even where a 45 s
        label does not: near an edge the classifier calls "mixed" every run
        whose |g| is below 3 SE, on both sides.
    start : dict, optional
        Warm starts {delay: u}, e.g. ``previous_fit.u_by_delay`` after one
        run more: Newton starts there instead of at the best point of the
        starting grid (evaluated only for the delays not given); a width
        that sat on its floor stays there.
    refit : iterable of int, optional
        With ``start``: the delays to optimise again; the others are only
        evaluated at their start (one likelihood each, a lower bound of
        their maximum), and optimised after all when one of them comes out
        the most likely. Default: all.
    plausible : (float, float), optional
        A box (f_r_rel, beta_factor) of plausible parameters the fit is
        confined to (`_Model.set_box`; the adaptive design's fits, whose
        early runs can leave the likelihood nearly flat). An optimum on the
        box's wall is not polished and gets no profile sigmas. Default: none.
    polish : bool
        Look along the f_r-beta ridge for a better optimum of the kept delay
        (`ident.tongue_ridge`; the design's updates between its full ones
        skip it, warm-started from a polished fit).

    Returns
    -------
    TongueFit

    Raises
    ------
    ValueError
        No usable runs, or runs all on one side of the tongue (the edge is
        then not bracketed); a delay_max or lapse out of range.
    """
    if isinstance(delay_max, bool) or int(delay_max) != delay_max or not 0 <= delay_max <= 20:
        raise ValueError(f"delay-max: expected a whole number in 0..20, found {delay_max!r}")
    if not 0 <= lapse < 0.5:
        raise ValueError(f"lapse: expected 0 <= lapse < 0.5, found {lapse!r}")
    keep = data.usable()
    n_used = int(keep.sum())
    if n_used == 0:
        raise ValueError(
            "runs: no usable coupled run (undetermined runs need a growth rate and its SE)"
        )
    if evidence not in EVIDENCE:
        raise ValueError(f"evidence: expected one of {', '.join(EVIDENCE)}, found {evidence!r}")
    in_ = _sides(data, evidence, keep)
    if in_.all() or (~in_).all():
        side = "inside the tongue (mixed/runaway)" if in_.all() else "outside (dual)"
        raise ValueError(
            f"runs: all {n_used} runs are {side}; the edges are not bracketed: "
            "expected runs on both sides of the tongue's edge"
        )
    w_min = _width_floor(data, keep, evidence) if edge_width_min is None else float(edge_width_min)
    if not (math.isfinite(w_min) and 0 <= w_min < _W_MAX):
        raise ValueError(f"edge-width-min: expected 0 <= w < {_W_MAX}, found {w_min!r}")
    results = {}
    starts = {} if start is None else dict(start)
    for d in range(int(delay_max) + 1):
        model = _Model(data, d, lapse, wbar_max, w_min, evidence)
        if plausible is not None:
            model.set_box(*plausible)
        free = [True, True, bool(fit_a_r_scale), True, bool(fit_label_offset)]
        u0 = None
        if d in starts:
            if not (np.shape(starts[d]) == (5,) and np.all(np.isfinite(starts[d]))):
                raise ValueError(f"start: expected a finite vector of 5 for delay {d}")
            others = [np.ravel(v) for k, v in starts.items() if k != d and np.size(v) == 5]
            U0 = np.array([np.asarray(starts[d], float), *others], float)
            U0 = U0[np.all(np.isfinite(U0), axis=1)]
            U0[:, 2], U0[:, 4] = U0[:, 2] * fit_a_r_scale, U0[:, 4] * fit_label_offset
            # the delay's own warm start or another delay's optimum, the more likely here: a
            # warm start can sit in a poorer basin (docs/identification.md, Estimator)
            nll0 = model.nll(U0)
            u0 = U0[int(np.argmin(np.where(np.isfinite(nll0), nll0, np.inf)))].copy()
            free[3] = bool(u0[3] > -49.0)  # a width on its floor stays there
        if u0 is None:
            # start: the best of a coarse grid over f_r and beta (nominal a_r, a wide
            # edge) and of the (f_r, beta) whose edges pass through the brackets' middles,
            # one batch (the match alone can sit in a poorer basin, the grid alone needs
            # a finer mesh)
            fg = np.linspace(-f_r_range, f_r_range, 21)
            bg = np.log(np.geomspace(0.4, 2.0, 7))
            FG, BG = np.meshgrid(fg, bg, indexing="ij")
            U0 = np.zeros((FG.size, 5))
            U0[:, 0], U0[:, 1], U0[:, 3] = FG.ravel(), BG.ravel(), math.log(0.02)
            ue = _edge_start(model, data.wbar[keep], data.abar[keep], in_, f_r_range)
            if ue is not None:
                U0 = np.vstack([ue[None, :], U0])
            u0 = U0[int(np.argmin(model.nll(U0)))]
        model.set_landau(u0)
        if refit is not None and d in starts and d not in set(refit):
            results[d] = (model, free, u0, float(model.nll(u0[None, :])[0]), None, False)
            continue
        results[d] = _fit_delay(model, u0, free, w_min)
        results[d] = _relandau(results[d])
        starts[d] = results[d][2]
    d_best = min(results, key=lambda d: results[d][3])
    if results[d_best][4] is None:  # only evaluated, and the most likely: optimise it
        model, free, u0 = results[d_best][:3]
        results[d_best] = _relandau(_fit_delay(model, u0, free, w_min))
        d_best = min(results, key=lambda d: results[d][3])
    # the kept delay only, one scan a fit; none on the box's wall (no sigmas there either)
    walled = results[d_best][0].on_wall(results[d_best][2])
    results[d_best] = results[d_best] if walled or not polish else _polish(results[d_best])
    model, free, U, f_min, H, converged = results[d_best]
    idx = np.nonzero(free)[0]
    try:
        if not np.all(np.isfinite(H)):
            raise np.linalg.LinAlgError("the Hessian is not finite")
        np.linalg.cholesky(H)
        C_u = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        # no curvature at the maximum (a flat top between the labels' probit steps): the
        # profile likelihood's sigmas of f_r and beta instead, the rest undefined
        C_u = np.full((idx.size, idx.size), np.nan)
        prof = _profile_sigmas(model, U, f_min) if free[0] and free[1] and not walled else None
        if prof is not None:
            i0, i1 = list(idx).index(0), list(idx).index(1)
            C_u[i0, i0], C_u[i1, i1] = prof[0] ** 2, prof[1] ** 2
            C_u[i0, i1] = C_u[i1, i0] = prof[2] * prof[0] * prof[1]
        converged = False
    f = data.f_r_nominal * (1 + U[0])
    b = data.beta_nominal * math.exp(U[1])
    s = math.exp(U[2])
    ew = math.exp(min(U[3], math.log(_W_MAX)))
    w = w_min + ew
    # Jacobian of (f_r, beta, s, w) with respect to the free u
    J = np.diag([data.f_r_nominal, b, s, ew, 1.0])[:, idx]
    C = J @ C_u @ J.T
    dg = np.diag(C)
    sig = np.where(np.isfinite(dg) & (dg >= 0), np.sqrt(np.abs(dg)), np.nan)
    if not free[3]:
        sig[3] = np.nan
    return TongueFit(
        f_r=float(f),
        f_r_sigma=float(sig[0]),
        beta=float(b),
        beta_sigma=float(sig[1]),
        a_r_scale=float(s),
        a_r_scale_sigma=float(sig[2]) if fit_a_r_scale else 0.0,
        delay_steps=int(d_best),
        edge_width=float(w),
        edge_width_sigma=float(sig[3]),
        label_offset=float(U[4]),
        label_offset_sigma=float(sig[4]) if fit_label_offset else 0.0,
        log_likelihood=float(-f_min),
        log_likelihood_by_delay={d: float(-r[3]) for d, r in results.items()},
        covariance=C,
        runs_used=n_used,
        runs_excluded=int(data.state.size - n_used),
        beta_nominal=data.beta_nominal,
        f_r_nominal=data.f_r_nominal,
        dt_s=data.dt_s,
        a_v=data.a_v,
        a_r=data.a_r,
        edge_width_min=w_min,
        converged=bool(converged),
        evidence=evidence,
        u_by_delay={d: r[2].copy() for d, r in results.items()},
        beta_amplitude_rad=model.growth_amplitude(),
    )


def _fit_delay(model, u0, free, w_min):
    """Newton from u0 at one delay; a width that collapses onto its floor is fixed there.

    A free width is first held on its floor (its most common optimum: runs separated
    without overlap, where Newton in ln w would walk to -inf a unit a step); it is
    freed only when one of the widths 0.1-3 times the floor (one batch) does better
    at that optimum.
    """
    free = list(free)
    if not free[3]:
        return (model, free) + _fit_free(model, u0, free)
    collapsed = math.log(0.05 * max(w_min, 1e-12))
    u1 = u0.copy()
    u1[3] = -50.0
    fixed = free.copy()
    fixed[3] = False
    res = _fit_free(model, u1, fixed)
    U = np.repeat(res[0][None, :], 4, axis=0)
    U[:, 3] = np.log(max(w_min, 1e-3) * np.array([0.1, 0.3, 1.0, 3.0]))
    v = model.nll(U)
    k = int(np.argmin(v))
    if not v[k] < res[1] - 1e-6:
        return (model, fixed) + res
    wide = _fit_free(model, U[k], free, stop=lambda u: u[3] < collapsed)
    if wide[0][3] < collapsed or not wide[1] < res[1]:
        # the width collapsed onto its floor after all: keep it there, the rest refitted
        u2 = wide[0].copy()
        u2[3] = -50.0
        res2 = _fit_free(model, u2, fixed)
        return (model, fixed) + (res2 if res2[1] < res[1] else res)
    return (model, free) + wide


def _relandau(result):
    """The fit at one delay with the Landau shifts set at its optimum, Newton again from there.

    The shifts of the measured growth rates (`ident.tongue_envelope.landau_shift`)
    are evaluated at one parameter vector (`_Model.set_landau`); set at the
    start, they are evaluated again at the optimum and the fit is continued
    from it (a step or two: the coefficient varies slowly with the parameters).
    """
    model, free, u = result[:3]
    if not (model.gauss.any() and np.all(np.isfinite(u))):
        return result
    model.set_landau(u)
    return (model, free) + tuple(_fit_free(model, u, free))


def _polish(result):
    """The fit at one delay, Newton again from a better point of its ridge (`_ridge_scan`)."""
    model, free = result[:2]
    res = result[2:]
    for _ in range(2):  # the ridge's other minima
        better = _ridge_scan(model, res[0], res[2], free, res[1])
        if better is None:
            break
        res = _fit_free(model, better, free)
    return (model, free) + tuple(res)


#: stencil steps in u (f_r relative, ln beta, ln s, ln w)
_H = np.array([1e-4, 1e-3, 1e-2, 5e-2, 5e-4])


def _fit_free(model, start, free, stop=None):
    """Newton on the free coordinates of u from start: (u, nll, Hessian, converged).

    ``stop(u)``, given, ends the iterations early once true at the full vector u.
    """
    idx = np.nonzero(free)[0]

    def fun(V):
        V = np.atleast_2d(V)
        U = np.repeat(start[None, :], V.shape[0], axis=0)
        U[:, idx] = V
        return model.nll(U)

    def stop_v(v):
        u = start.copy()
        u[idx] = v
        return stop(u)

    v, f0, _g, H, ok, _it = _newton(fun, start[idx], _H[idx], stop=None if stop is None else stop_v)
    u = start.copy()
    u[idx] = v
    return u, f0, H, ok


def _edge_observations(wbar, abar, inside, rows):
    """The edges the runs bracket: (row index, 0 low / 1 high, middle of the bracket) each.

    Per row, sorted in wbar: the first change from outside to inside is the low edge's
    bracket, the last change from inside to outside the high edge's.
    """
    obs = []
    for j, row in enumerate(rows):
        m = abar == row
        o = np.argsort(wbar[m])
        ws, ins = wbar[m][o], inside[m][o]
        up = np.nonzero(~ins[:-1] & ins[1:])[0]
        down = np.nonzero(ins[:-1] & ~ins[1:])[0]
        if up.size:
            obs.append((j, 0, 0.5 * (ws[up[0]] + ws[up[0] + 1])))
        if down.size and (not up.size or down[-1] > up[0]):
            obs.append((j, 1, 0.5 * (ws[down[-1]] + ws[down[-1] + 1])))
    return obs


def _edge_start(model, wbar, abar, inside, f_r_range, iters=12):
    """Newton's start at one delay: the (f_r, beta) whose edges pass through the brackets.

    Gauss-Newton on the residuals (predicted edge on the nominal axis, wbar_edge f_r /
    f_nom, minus the middle of its bracket) in v = (f_r / f_nom - 1, ln beta / beta_nom)
    from the nominal values, the Jacobian by forward differences, each iteration one
    `stability.sampled_edges_many` call of three parameter sets (a few edges each,
    where the grid start evaluates the likelihood at 369 sets). One edge fixes f_r
    alone (beta nominal). Returns u (a_r scale 1, width 0.02) or None when there is no
    bracket, an edge is lost on the way or the match leaves the plausible range.
    """
    obs = _edge_observations(wbar, abar, inside, model.rows)
    if not obs:
        return None
    jj = np.array([o[0] for o in obs])
    kk = np.array([o[1] for o in obs])
    y = np.array([o[2] for o in obs])
    n_free = 2 if len(obs) >= 2 else 1
    h = np.array([1e-4, 1e-2])[:n_free]
    v = np.zeros(n_free)
    for _ in range(iters):
        V = np.repeat(v[None, :], n_free + 1, axis=0)
        V[1:] += np.diag(h)
        U = np.zeros((V.shape[0], 5))
        U[:, :n_free] = V
        pred = model.edges_nominal(U)  # (sets, rows, 2)
        r = pred[:, jj, kk] - y[None, :]
        if not np.all(np.isfinite(r)):
            return None
        J = (r[1:] - r[0][None, :]).T / h[None, :]
        step = np.linalg.lstsq(J, -r[0], rcond=None)[0]
        step = np.clip(step, [-0.02, -0.5][:n_free], [0.02, 0.5][:n_free])
        v = v + step
        if abs(v[0]) > 2 * f_r_range or (n_free > 1 and abs(v[1]) > math.log(5.0)):
            return None
        if np.all(np.abs(step) < 0.1 * h):
            break
    u = np.zeros(5)
    u[:n_free] = v
    u[3] = math.log(0.02)
    return u


def _width_floor(data, keep, evidence="labels") -> float:
    """Half the median wbar step between neighbouring runs of a row on opposite sides.

    A run is inside when mixed or runaway, or undetermined with a growth rate
    > 0; the brackets are the neighbours (in wbar, within a row) whose sides
    differ; 0 when there is none.
    """
    inside = _sides(data, evidence, keep)
    w, a = data.wbar[keep], data.abar[keep]
    steps = []
    for row in np.unique(a):
        m = a == row
        o = np.argsort(w[m])
        ws, ins = w[m][o], inside[m][o]
        flip = ins[1:] != ins[:-1]
        steps += list(np.diff(ws)[flip & (np.diff(ws) > 0)])
    return 0.5 * float(np.median(steps)) if steps else 0.0
