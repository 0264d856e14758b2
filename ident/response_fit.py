"""System identification from the response curve: f_r and beta from X(wbar) at fixed abar.

A response curve (`interreality response`, the paper's Fig. 4) is the
amplitude of the final state against the nominal wbar at one abar, swept up
and down with continuation: each point starts from the loop state the
previous one ended in (kicked to ``kick`` when at rest, started afresh from
phi0 after going over the top). The experimenter sets omega_v = wbar 2 pi
f_nom; the pendulum's true f_r and beta are unknown. On the true axis a
point sits at wbar_true = wbar f_nom / f_r, so the curve's edges (the
sampled-data tongue's edges at that abar, where X falls to rest) and its
peak (the wbar of the largest X, where the locked orbit's amplitude is
largest) move with f_r, and the curve's width and height with beta.

Forward model: the sweep itself, replayed with the toolkit's own loop step
(`stability.step.loop_lanes`, many parameter sets in lanes at once) at
(beta_v = beta_nom, beta_r = beta, f_r, delay), the same continuation and
the same measured quantity as the file: the paper's X (max |theta| over
25 s <= t <= duration) or, for settled curves, the settled amplitude (max
|theta| over the last ten periods of the real pendulum once the amplitude
changes by less than 1 % over ten periods, or at the cap). The estimate
minimises the sum of squares

    S(f_r, beta) = sum_i (X_model,i - X_i)^2

over the points of both sweeps (on u = (f_r / f_nom - 1, ln(beta /
beta_nom)): the best point of a starting grid, a pattern search from there,
which a sum of squares made rough by jumps between coexisting branches
does not stop, then Levenberg-Marquardt with the Jacobian a central
difference evaluated as one batch), with the covariance
sigma^2 (J^T J)^-1, sigma^2 = S / (n - 2) (the residual scatter, which holds
measurement noise and what the model leaves out alike), carried to (f_r,
beta) by the Jacobian of the transformation.

Reference: V. Gintautas and A. W. Hubler, Phys. Rev. E 75, 057201 (2007),
Fig. 4 and eqs. (1)-(3); its closing remark on identification from the peak
of the response curve.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numba
import numpy as np

from stability import DampingModel, LoopParameters
from stability.step import (
    STATE_PHI,
    STATE_TH,
    W_ROWS,
    W_THETA,
    initial_state,
    loop_lanes,
    parameter_vectors,
)

from .response_data import ResponseData, ResponseFit

__all__ = ["fit_response", "response_model"]

#: window of the paper's X: max |theta| for t >= this [s] (to the end of the first duration)
X_WINDOW_START_S = 25.0
#: the settled amplitude: relative change over ten periods below this (`rig.SettleRule`'s 1 %)
SETTLE_REL = 0.01
#: an amplitude below this [rad] counts as at rest (settled)
REST_RAD = 1e-4


@numba.njit(cache=True, nogil=True)
def _sweeps(P, x_first, x_kick, n_first, n_x0, per_steps, max_seg, settle, out):
    """Replay the sweeps in lanes: P (points, PAR_SIZE, lanes); out (points, lanes)."""
    npts, _, L = P.shape
    xs = x_first.copy()
    w = np.empty((W_ROWS, L))
    xm = np.zeros(L)
    am = np.zeros(L)
    prev = np.zeros(L)
    run = np.zeros(L, np.bool_)
    done = np.zeros(L, np.bool_)
    for j in range(npts):
        ps = P[j]
        for i in range(L):
            xm[i] = 0.0
            am[i] = 0.0
            run[i] = False
        for n in range(n_first):
            loop_lanes(xs, ps, w)
            for i in range(L):
                th = abs(w[W_THETA, i])
                if n >= n_x0 and th > xm[i]:
                    xm[i] = th
                if n >= n_first - per_steps and th > am[i]:
                    am[i] = th
                if th >= math.pi or not math.isfinite(th):
                    run[i] = True
        if settle:
            for i in range(L):
                done[i] = run[i] or am[i] < REST_RAD
            for _s in range(max_seg):
                alldone = True
                for i in range(L):
                    alldone = alldone and done[i]
                if alldone:
                    break
                for i in range(L):
                    prev[i] = am[i]
                    am[i] = 0.0
                for _n in range(per_steps):
                    loop_lanes(xs, ps, w)
                    for i in range(L):
                        th = abs(w[W_THETA, i])
                        if th > am[i]:
                            am[i] = th
                        if th >= math.pi or not math.isfinite(th):
                            run[i] = True
                for i in range(L):
                    if not done[i]:
                        done[i] = (
                            run[i]
                            or am[i] < REST_RAD
                            or abs(am[i] - prev[i]) <= SETTLE_REL * prev[i]
                        )
        for i in range(L):
            if run[i]:
                out[j, i] = np.nan
            else:
                out[j, i] = am[i] if settle else xm[i]
            # continuation: afresh after going over the top, kicked when at rest
            if run[i]:
                for k in range(xs.shape[0]):
                    xs[k, i] = x_first[k, i]
            elif max(abs(xs[STATE_TH, i]), abs(xs[STATE_PHI, i])) < x_kick[STATE_PHI, 0]:
                for k in range(xs.shape[0]):
                    xs[k, i] = x_kick[k, 0]


def response_model(
    data: ResponseData,
    f_r,
    beta,
    *,
    delay_steps: int = 0,
    a_r_scale: float = 1.0,
) -> np.ndarray:
    """The model's amplitudes of every point at many parameter sets at once.

    Parameters
    ----------
    data : ResponseData
    f_r, beta : array_like, shape (k,)
        True natural frequency [Hz] and linear damping [1/s] of each set.
    delay_steps : int
        Actuator delay [loop steps].
    a_r_scale : float
        True a_r over the nominal (abar_true = abar sqrt(s)).

    Returns
    -------
    ndarray, shape (k, sweeps, points)
        X (or the settled amplitude) [rad] of each point in each sweep's
        order, NaN where the model goes over the top.
    """
    f = np.atleast_1d(np.asarray(f_r, float))
    b = np.broadcast_to(np.asarray(beta, float), f.shape)
    if not (np.all(f > 0) and np.all(b > 0) and np.all(np.isfinite(f + b))):
        raise ValueError("f_r, beta: expected finite numbers > 0")
    d = int(delay_steps)
    a_r = data.abar if data.a_r is None else data.a_r
    a_v = data.abar**2 / a_r
    a_r_true = a_r * a_r_scale
    dm = data.damping or DampingModel(data.beta_nominal)
    ns = len(data.sweeps)
    npts = data.sweeps[0][0].size
    lanes = []
    for fk, bk in zip(f, b, strict=True):
        base = LoopParameters(
            beta_v_per_s=data.beta_nominal,
            f_r_hz=float(fk),
            dt_s=data.dt_s,
            damping_r=DampingModel(float(bk), dm.quadratic_per_rad, dm.coulomb_rad_per_s2),
            delay_steps=d,
        )
        for w, _x in data.sweeps:
            # omega_v = wbar_true 2 pi f_r = wbar 2 pi f_nom: the experimenter's setting
            lanes.append(parameter_vectors(base, w * data.f_r_nominal / fk, a_v, a_r_true))
    P = np.ascontiguousarray(np.stack(lanes, axis=2))  # (points, PAR_SIZE, lanes)
    L = P.shape[2]
    x_first = np.repeat(initial_state(data.phi0_rad, d)[:, None], L, axis=1)
    x_kick = initial_state(data.kick_rad, d)[:, None].copy()
    n_first = int(round(data.duration_s / data.dt_s))
    n_x0 = int(round(X_WINDOW_START_S / data.dt_s))
    per = max(int(round(10.0 / (float(f.min()) * data.dt_s))), 1)
    extra = max(data.max_duration_s - data.duration_s, 0.0)
    max_seg = int(math.ceil(extra / (per * data.dt_s))) if data.settled else 0
    out = np.empty((npts, L))
    _sweeps(P, x_first, x_kick, n_first, n_x0, min(per, n_first), max_seg, data.settled, out)
    return out.T.reshape(f.size, ns, npts)


#: stencil steps in u = (f_r / f_nom - 1, ln beta / beta_nom)
_H = np.array([1e-3, 2e-2])
#: beta over nominal on the starting grid
_BETA_FACTORS = (0.5, 0.7, 1.0, 1.4, 2.0)


def fit_response(
    data: ResponseData,
    *,
    delay_steps: int | None = 0,
    delay_max: int = 2,
    a_r_scale: float = 1.0,
    f_r_range: float = 0.05,
    max_iter: int = 12,
) -> ResponseFit:
    """Least-squares f_r and beta from a response curve (the module's equation).

    Parameters
    ----------
    data : ResponseData
    delay_steps : int or None
        Actuator delay the model uses [loop steps] (e.g. a tongue fit's);
        None: each of 0..delay_max is fitted and the one of the smallest sum
        of squares kept (equal noise, so the largest Gaussian likelihood).
    delay_max : int
        Largest delay tried when ``delay_steps`` is None [loop steps].
    a_r_scale : float
        True a_r over nominal the model uses (e.g. a tongue fit's).
    f_r_range : float
        Relative half range of the starting grid in f_r around the nominal
        (11 values, times beta factors 0.5, 0.7, 1, 1.4 and 2); from its best
        point a pattern search (a 3 x 3 stencil of steps halved down to 2e-5
        in f_r / f_nom and 2e-3 in ln beta, each stencil one batch), then
        Levenberg-Marquardt.
    max_iter : int
        Levenberg-Marquardt iterations at most.

    Returns
    -------
    ResponseFit

    Raises
    ------
    ValueError
        Fewer than four measured points, or a model that goes over the top
        at every starting point.
    """
    if not (0 < f_r_range < 0.5):
        raise ValueError(f"f_r_range: expected 0 < range < 0.5, found {f_r_range!r}")
    if delay_steps is None:
        if isinstance(delay_max, bool) or int(delay_max) != delay_max or not 0 <= delay_max <= 20:
            raise ValueError(f"delay-max: expected a whole number in 0..20, found {delay_max!r}")
        fits = [
            fit_response(
                data, delay_steps=d, a_r_scale=a_r_scale, f_r_range=f_r_range, max_iter=max_iter
            )
            for d in range(int(delay_max) + 1)
        ]
        best = min(fits, key=lambda f: f.residual_rad)
        return replace(
            best,
            model_evaluations=sum(f.model_evaluations for f in fits),
            residual_by_delay={f.delay_steps: f.residual_rad for f in fits},
        )
    if isinstance(delay_steps, bool) or int(delay_steps) != delay_steps or delay_steps < 0:
        raise ValueError(f"delay_steps: expected a whole number >= 0, found {delay_steps!r}")
    obs = np.stack([s[1] for s in data.sweeps])  # (sweeps, points)
    m = np.isfinite(obs)
    y = obs[m]
    fn, bn = data.f_r_nominal, data.beta_nominal
    evals = [0]

    def resid(U):
        U = np.atleast_2d(U)
        X = response_model(
            data,
            fn * (1 + U[:, 0]),
            bn * np.exp(U[:, 1]),
            delay_steps=delay_steps,
            a_r_scale=a_r_scale,
        )
        evals[0] += U.shape[0]
        r = X[:, m] - y[None, :]
        return np.where(np.isfinite(r), r, 10.0)  # over the top where the data are not

    fg, bg = np.meshgrid(np.linspace(-f_r_range, f_r_range, 11), np.log(_BETA_FACTORS))
    U0 = np.stack([fg.ravel(), bg.ravel()], axis=1)
    S0 = np.sum(resid(U0) ** 2, axis=1)
    u = U0[int(np.argmin(S0))].copy()
    S = float(np.min(S0))
    # pattern search on a 3 x 3 stencil, its steps halved when the centre stays best: the
    # sum of squares is rough where a sweep jumps between coexisting branches
    step = np.array([f_r_range / 10, 0.2])
    offs = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1) if (i, j) != (0, 0)], float)
    while step[0] > 2e-5 or step[1] > 2e-3:
        trial = u + offs * step
        St = np.sum(resid(trial) ** 2, axis=1)
        k = int(np.argmin(St))
        if St[k] < S:
            u, S = trial[k].copy(), float(St[k])
        else:
            step = step / 2

    def linearised(u):
        # residuals, their sum of squares and the central-difference Jacobian at u
        # (one batch of five parameter sets)
        st = np.repeat(u[None, :], 5, axis=0)
        st[1, 0] += _H[0]
        st[2, 0] -= _H[0]
        st[3, 1] += _H[1]
        st[4, 1] -= _H[1]
        R = resid(st)
        J = np.stack([(R[1] - R[2]) / (2 * _H[0]), (R[3] - R[4]) / (2 * _H[1])], axis=1)
        return R[0], float(np.sum(R[0] ** 2)), J

    lam, converged = 1e-2, False
    for _ in range(int(max_iter)):
        r, S, J = linearised(u)
        A, g = J.T @ J, J.T @ r
        stepped = False
        for _t in range(4):
            du = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            trial = u + du
            St = float(np.sum(resid(trial)[0] ** 2))
            if St < S:
                u, S, lam, stepped = trial, St, max(lam / 5, 1e-6), True
                break
            lam *= 10
        if not stepped or (abs(du[0]) < 2e-5 and abs(du[1]) < 2e-3):
            converged = True
            break
    # covariance at the estimate: sigma^2 (J^T J)^-1 with J there
    r, S, J = linearised(u)
    n = y.size
    s2 = S / max(n - 2, 1)
    f = fn * (1 + u[0])
    b = bn * math.exp(u[1])
    try:
        C_u = s2 * np.linalg.inv(J.T @ J)
        T = np.diag([fn, b])
        C = T @ C_u @ T.T
    except np.linalg.LinAlgError:
        C = np.full((2, 2), np.nan)
        converged = False
    dg = np.diag(C)
    sig = np.where(np.isfinite(dg) & (dg > 0), np.sqrt(np.abs(dg)), np.nan)
    xm = r + y  # the model's amplitudes at the estimate
    w_all = np.stack([s[0] for s in data.sweeps])[m]
    return ResponseFit(
        f_r=float(f),
        f_r_sigma=float(sig[0]),
        beta=float(b),
        beta_sigma=float(sig[1]),
        covariance=C,
        residual_rad=math.sqrt(s2),
        n_points=int(n),
        delay_steps=int(delay_steps),
        a_r_scale=float(a_r_scale),
        peak_wbar=data.peak_wbar(),
        peak_wbar_model=float(w_all[int(np.argmax(xm))]),
        model_evaluations=evals[0],
        converged=bool(converged),
        residual_by_delay={int(delay_steps): math.sqrt(s2)},
    )
