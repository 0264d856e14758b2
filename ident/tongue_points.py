"""Which runs to make next, from a tongue fit: the predicted edges, the D-optimal run,
the run that tells two delays apart.

Reference: V. Gintautas and A. W. Hubler, Phys. Rev. E 75, 057201 (2007),
eqs. (1)-(3); the model and its coordinates are `ident.tongue_model`'s.
"""

from __future__ import annotations

import math

import numpy as np

from stability import PAPER
from stability.sampled_many import sampled_edges_many, spectral_radius_many

from .tongue_data import TongueData, TongueFit
from .tongue_envelope import _window_a2, noise_kick, true_lever, wander_variance
from .tongue_model import GROWTH_MODEL_REL, GROWTH_MODEL_SE, SATURATED_RAD, _Model

__all__ = [
    "GROWTH_WINDOW_PER_S",
    "band_points",
    "discriminating_point",
    "edge_points",
    "growth_window",
    "next_point",
    "predicted_wander",
    "rest_rate",
]

#: the rest state's growth rates [1/s] of the runs that enter the likelihood by their measured
#: rate (evidence "growth"): started at phi0 = 0.03 rad and run 45 s, runs of rate above about
#: 0.01 1/s grew beyond `ident.tongue_model.SATURATED_RAD` (X 0.14-0.44 rad at measured rates
#: 0.009-0.025 1/s) and count by their label, runs decaying faster than about 0.045 1/s ended
#: below the classifier's floor ("dual", a label; -0.047 and -0.042 1/s ended undetermined,
#: -0.049 and -0.065 dual) (sim backend, truths f_r 1.60 / 1.55 Hz, beta 0.60 / 0.35 1/s,
#: abar 0.25 and 0.4, bench_ident.py --tongue)
GROWTH_WINDOW_PER_S = (-0.045, 0.01)


def growth_window(gth, low=GROWTH_WINDOW_PER_S[0], high=GROWTH_WINDOW_PER_S[1]):
    """Probability that a run of rest-state rate ``gth`` [1/s] enters by its growth rate.

    Phi((high - gth) / s) Phi((gth - low) / s), s^2 = `GROWTH_MODEL_SE`^2 +
    (`GROWTH_MODEL_REL` gth)^2 + 0.003^2 (the window's own spread).
    """
    from scipy.special import ndtr

    s = np.sqrt(GROWTH_MODEL_SE**2 + (GROWTH_MODEL_REL * gth) ** 2 + 0.003**2)
    return ndtr((high - gth) / s) * ndtr((gth - low) / s)


def rest_rate(fit: TongueFit, wbar, abar) -> np.ndarray:
    """The rest state's rate sigma = ln(rho(M)) / dt [1/s] at nominal points, at the fit.

    rho(M) the spectral radius of the loop step's Jacobian
    (`stability.spectral_radius_many`) with the fit's f_r, beta, lever scale
    and delay, at the true axes wbar f_nom / f_r and abar sqrt(s).
    """
    rho = spectral_radius_many(
        np.asarray(wbar, float) * fit.f_r_nominal / fit.f_r,
        np.asarray(abar, float) * math.sqrt(fit.a_r_scale),
        fit.beta_nominal,
        fit.f_r,
        fit.dt_s,
        delay_steps=fit.delay_steps,
        beta_r=fit.beta,
    )
    return np.log(rho) / fit.dt_s


def predicted_wander(fit: TongueFit, wbar, abar, delay, gth, noise_rad, phi0_rad=0.03):
    """The wander variance of candidate runs' measured growth rates [1/s^2], before they are run.

    The fit's likelihood adds to each measured rate's variance the noise-driven
    wander of its envelope (`ident.tongue_envelope.wander_variance`, from the
    run's measured X and rate); for a run not yet made, X is predicted from
    its start and its rest-state rate gth [1/s] under the parameters of
    ``delay`` (``fit.u_by_delay``): X = phi0 exp(gth t_X), t_X the end of the
    run (`PAPER.duration_s`) when growing, the start of X's window
    (`PAPER.x_from_s`) when decaying, clipped to [noise_rad,
    `SATURATED_RAD`] (a run decays into the noise, a growing one saturates),
    and the window's mean A^2 is `_window_a2` of it. The kick of the
    critical mode (`noise_kick`) is that at the candidate's own point.

    Parameters
    ----------
    fit : TongueFit
    wbar, abar : array_like, shape (c,)
        Candidates on the nominal axes.
    delay : int
        [steps]; its optimum ``fit.u_by_delay[delay]`` (the fit's estimate when absent).
    gth : array_like, shape (c,)
        The rest state's rate at the candidates under that delay [1/s].
    noise_rad : float or None
        The measurement noise's standard deviation [rad] (None or 0: no wander, zeros).
    phi0_rad : float
        The runs' start angle [rad].

    Returns
    -------
    ndarray, shape (c,)
    """
    w = np.atleast_1d(np.asarray(wbar, float))
    a = np.atleast_1d(np.asarray(abar, float))
    if not noise_rad:
        return np.zeros(w.size)
    u = fit.u_by_delay.get(int(delay))
    if u is None:
        f, b, s = fit.f_r, fit.beta, fit.a_r_scale
    else:
        f = fit.f_r_nominal * (1 + u[0])
        b, s = fit.beta_nominal * math.exp(u[1]), math.exp(u[2])
    # the lever apart as in the likelihood (`true_lever`)
    a_v, a_r = true_lever(a, s, fit.a_v, fit.a_r)
    kick = noise_kick(
        w * fit.f_r_nominal / f, a_v, a_r, fit.beta_nominal, f, fit.dt_s, int(delay), b
    )
    g = np.nan_to_num(np.asarray(gth, float))
    t_x = np.where(g >= 0, PAPER.duration_s, PAPER.x_from_s)
    x = np.clip(abs(phi0_rad) * np.exp(np.clip(g * t_x, -50, 50)), noise_rad, SATURATED_RAD)
    a2 = _window_a2(x, g, fit.f_r_nominal)
    return np.nan_to_num(wander_variance(kick, float(noise_rad), a2, fit.dt_s, fit.f_r_nominal))


def edge_points(fit: TongueFit, abar, offsets=(-0.004, -0.002, 0.0, 0.002, 0.004)):
    """Runs to make next: nominal (wbar, abar) about the edges the fit predicts.

    The sampled edges at the estimate (`stability.sampled_edges_many` at
    beta_v = beta_nominal, beta_r = beta, f_r, delay), moved to the nominal
    axes (wbar_nominal = wbar_true f_r / f_nom, abar_nominal = abar_true /
    sqrt(s)), plus the offsets: the runs that carry the most information on
    the edges' places (the probit's slope is largest there).

    Parameters
    ----------
    fit : TongueFit
    abar : array_like, shape (m,)
        Nominal couplings of the rows.
    offsets : sequence of float
        Offsets in nominal wbar from each edge.

    Returns
    -------
    wbar, abar : ndarray, shape (p,)
        The points (rows with no edge at the estimate are skipped).
    """
    a = np.atleast_1d(np.asarray(abar, float))
    off = np.asarray(offsets, float)
    e = sampled_edges_many(
        a * math.sqrt(fit.a_r_scale),
        fit.beta_nominal,
        fit.f_r,
        fit.dt_s,
        delay_steps=fit.delay_steps,
        beta_r=fit.beta,
    )
    W, A = [], []
    for j in range(a.size):
        for edge in (e.wbar_low[0, j], e.wbar_high[0, j]):
            if math.isfinite(edge):
                W += list(edge * fit.f_r / fit.f_r_nominal + off)
                A += [a[j]] * off.size
    return np.array(W), np.array(A)


def next_point(
    fit: TongueFit,
    wbar,
    abar,
    *,
    lapse: float = 1e-3,
    informative_growth: float | None = None,
    growth_se: float | None = None,
    growth_var=None,
) -> dict:
    """The D-optimal next run among candidates, on the fit's Laplace posterior.

    A run at x is a binary observation with p(x) = p_in at the estimate; its
    expected Fisher information on theta = (f_r, beta) is
    I(x) = grad p grad p^T / (p (1 - p)) (Bernoulli), and the chosen x
    maximises ln det(P + I(x)), P the posterior precision of (f_r, beta)
    (the inverse of the fit's covariance block): the run that shrinks the
    uncertainty ellipse's area most. The gradient is a central difference
    (steps of 1e-4 f_r and 1e-2 beta) evaluated with the candidates as one
    batch of parameter sets.

    Parameters
    ----------
    fit : TongueFit
    wbar, abar : array_like, shape (c,)
        Candidate runs on the nominal axes.
    lapse : float
    informative_growth : float, optional
        With an undithered encoder (`TongueData.quantum_rad`), runs whose
        rest-state growth rate gth is below this [1/s] end in the
        quantisation zone and tell nothing of the edge's place beyond a
        censored bound (`ident.tongue_model.QUANTISED_GROWTH_PER_S`): each
        candidate's information is weighted by Phi((gth - g_c) / s), s^2 =
        `GROWTH_MODEL_SE`^2 + (`GROWTH_MODEL_REL` gth)^2, the probability that
        it grows out of the zone. Default: no weight.
    growth_se : float, optional
        The classifier's SE of a run's growth rate [1/s] (evidence
        "growth"): a run whose rest-state rate gth lies in the window of
        measured rates (`growth_window`, probability q) is a Gaussian
        observation of gth, Fisher information grad gth grad gth^T / s^2,
        s^2 = growth_se^2 + `GROWTH_MODEL_SE`^2 + (`GROWTH_MODEL_REL` gth)^2;
        the candidate's information is q times that plus (1 - q) times the
        Bernoulli term (a label). Default: the Bernoulli term only.
    growth_var : array_like, shape (c,), optional
        More variance of each candidate's measured rate [1/s^2], added to s^2:
        the noise-driven wander of its envelope (`predicted_wander`), as in
        the fit's likelihood. Default: none.

    Returns
    -------
    dict
        ``wbar``, ``abar`` of the choice, ``index`` among the candidates,
        ``log_det_gain`` (ln det(P + I) - ln det P) and ``gains`` (all
        candidates', a list).
    """
    w = np.atleast_1d(np.asarray(wbar, float))
    a = np.atleast_1d(np.asarray(abar, float))
    if w.size == 0 or w.shape != a.shape:
        raise ValueError("candidates: expected wbar and abar of one length >= 1")
    C = np.asarray(fit.covariance)[:2, :2]
    if not np.all(np.isfinite(C)):
        raise ValueError("fit: its covariance is undefined; expected a converged fit")
    try:
        P = np.linalg.inv(C)
    except np.linalg.LinAlgError:
        raise ValueError("fit: its covariance is singular; expected a converged fit") from None
    data = TongueData(
        w,
        a,
        ["mixed"] * w.size,
        beta_nominal=fit.beta_nominal,
        f_r_nominal=fit.f_r_nominal,
        dt_s=fit.dt_s,
    )
    model = _Model(data, fit.delay_steps, lapse, 3.0, 0.0)
    u = np.array(
        [
            fit.f_r / fit.f_r_nominal - 1,
            math.log(fit.beta / fit.beta_nominal),
            math.log(fit.a_r_scale),
            math.log(fit.edge_width),
        ]
    )
    hf, hb = 1e-4, 1e-2
    U = np.repeat(u[None, :], 5, axis=0)
    U[1, 0] += hf
    U[2, 0] -= hf
    U[3, 1] += hb
    U[4, 1] -= hb
    p = model.prob(U)[0]  # (5, c): the runs in the candidates' order
    dp_df = (p[1] - p[2]) / (2 * hf * fit.f_r_nominal)
    dp_db = (p[3] - p[4]) / (fit.beta * (math.exp(hb) - math.exp(-hb)))
    g = np.stack([dp_df, dp_db], axis=1)
    var = np.clip(p[0] * (1 - p[0]), 1e-12, None)
    if informative_growth is not None:
        from scipy.special import ndtr

        gth = rest_rate(fit, w, a)
        sd = np.sqrt(GROWTH_MODEL_SE**2 + (GROWTH_MODEL_REL * gth) ** 2)
        var = var / np.clip(ndtr((gth - informative_growth) / sd), 1e-12, None)
    info = g[:, :, None] * g[:, None, :] / var[:, None, None]
    if growth_se is not None:
        f5 = fit.f_r * np.ones(5)
        f5[1] += hf * fit.f_r_nominal
        f5[2] -= hf * fit.f_r_nominal
        b5 = fit.beta * np.exp(np.array([0.0, 0.0, 0.0, hb, -hb]))
        rho = spectral_radius_many(
            w[None, :] * fit.f_r_nominal / f5[:, None],
            np.broadcast_to(a[None, :] * math.sqrt(fit.a_r_scale), (5, w.size)),
            fit.beta_nominal,
            f5[:, None],
            fit.dt_s,
            delay_steps=fit.delay_steps,
            beta_r=b5[:, None],
        )
        gth = np.log(rho) / fit.dt_s
        gg = np.stack(
            [
                (gth[1] - gth[2]) / (2 * hf * fit.f_r_nominal),
                (gth[3] - gth[4]) / (fit.beta * (math.exp(hb) - math.exp(-hb))),
            ],
            axis=1,
        )
        vg = growth_se**2 + GROWTH_MODEL_SE**2 + (GROWTH_MODEL_REL * gth[0]) ** 2
        if growth_var is not None:
            vg = vg + np.broadcast_to(np.asarray(growth_var, float), vg.shape)
        q = growth_window(gth[0])[:, None, None]
        info = q * gg[:, :, None] * gg[:, None, :] / vg[:, None, None] + (1 - q) * info
    _, ld0 = np.linalg.slogdet(P)
    gains = np.linalg.slogdet(P[None, :, :] + info)[1] - ld0
    k = int(np.argmax(gains))
    return {
        "wbar": float(w[k]),
        "abar": float(a[k]),
        "index": k,
        "log_det_gain": float(gains[k]),
        "gains": [float(x) for x in gains],
    }


def discriminating_point(
    fit: TongueFit, wbar, abar, delays, growth_se=None, noise_rad=None, phi0_rad=0.03
) -> dict:
    """The candidate run whose growth rate best tells two delays apart.

    For delays d1 and d2 (their optima in ``fit.u_by_delay``) the rest
    state's growth rates g_d = ln(rho(M)) / dt at each candidate
    (`stability.spectral_radius_many`) are compared; the chosen run has the
    largest |g_d1 - g_d2| / sigma,

        sigma^2 = se^2 + (v_d1 + v_d2) / 2 + s0^2 + (c g_d1)^2 + (c g_d2)^2,

    se the classifier's SE of a rate (``growth_se``), v_d the wander
    variance of the run's rate under delay d (`predicted_wander`, with
    ``noise_rad``), s0 and c the growth model's error (`GROWTH_MODEL_SE`,
    `GROWTH_MODEL_REL`): the predicted noise of the one measured rate that
    is to decide between them, as the fit's likelihood has it. That ratio is
    weighted by the probability under each delay that the run enters by its
    rate (`growth_window`: a run that saturates or ends dual tells its label
    only). Half its square is the expected difference in ln L between the
    two delays the run adds (for a Gaussian rate of that sigma).

    Parameters
    ----------
    fit : TongueFit
    wbar, abar : array_like, shape (c,)
        Candidates on the nominal axes.
    delays : (int, int)
    growth_se : float, optional
        The classifier's SE of a run's rate [1/s] (default 0).
    noise_rad : float, optional
        The measurement noise [rad] (default: no wander).
    phi0_rad : float
        The runs' start angle [rad] (`predicted_wander`).

    Returns
    -------
    dict
        ``wbar``, ``abar``, ``index``, ``separation`` (the largest
        weighted |g_d1 - g_d2| / sigma) and ``rates`` (g_d1 and g_d2 at the
        chosen run [1/s]).
    """
    w = np.atleast_1d(np.asarray(wbar, float))
    a = np.atleast_1d(np.asarray(abar, float))
    if w.size == 0 or w.shape != a.shape:
        raise ValueError("candidates: expected wbar and abar of one length >= 1")
    g, v = [], []
    for d in delays:
        u = fit.u_by_delay[d]
        f = fit.f_r_nominal * (1 + u[0])
        b = fit.beta_nominal * math.exp(u[1])
        rho = spectral_radius_many(
            w * fit.f_r_nominal / f,
            a * math.sqrt(math.exp(u[2])),
            fit.beta_nominal,
            f,
            fit.dt_s,
            delay_steps=int(d),
            beta_r=b,
        )
        g.append(np.log(rho) / fit.dt_s)
        v.append(predicted_wander(fit, w, a, d, g[-1], noise_rad, phi0_rad))
    sig = np.sqrt(
        (growth_se or 0.0) ** 2
        + 0.5 * (v[0] + v[1])
        + GROWTH_MODEL_SE**2
        + (GROWTH_MODEL_REL * g[0]) ** 2
        + (GROWTH_MODEL_REL * g[1]) ** 2
    )
    # only a run that enters by its growth rate under both delays tells them apart by it
    sep = np.abs(g[0] - g[1]) / sig * growth_window(g[0]) * growth_window(g[1])
    k = int(np.argmax(sep))
    return {
        "wbar": float(w[k]),
        "abar": float(a[k]),
        "index": k,
        "separation": float(sep[k]),
        "rates": (float(g[0][k]), float(g[1][k])),
    }


def band_points(
    rows, beta_nominal, f_r_nominal, dt_s, f_r, beta_r, delay_steps, span=0.04, step=0.01
):
    """A fixed band design: runs every ``step`` within ``span`` of the sampled edges of a guess.

    For each row abar_j, the sampled-data edges (`stability.sampled_boundaries`)
    of the pendulum (f_r, beta_r, delay) coupled to the virtual one at
    ``beta_nominal``, mapped to the nominal axis the experimenter sets,
    wbar_nom = wbar_true f_r / f_nom, and the points wbar_nom + k ``step``,
    |k step| <= ``span``, about each of them.

    Parameters
    ----------
    rows : sequence of float
        Couplings abar.
    beta_nominal, f_r_nominal, dt_s : float
        [1/s], [Hz], [s].
    f_r, beta_r : float
        The guess (or, in a rehearsal, the truth) [Hz], [1/s].
    delay_steps : int
    span, step : float
        In nominal wbar.

    Returns
    -------
    wbar, abar : list of float
        The runs, row by row, the lower edge's band first.
    """
    from stability import sampled_boundaries

    e = sampled_boundaries(
        list(rows), beta_nominal, f_r, dt_s, delay_steps=delay_steps, beta_r=beta_r
    )
    W, A = [], []
    for i, a in enumerate(rows):
        for edge in (e.wbar_low[i], e.wbar_high[i]):
            w = edge * f_r / f_r_nominal + np.arange(-span, span + 1e-9, step)
            W += list(w)
            A += [a] * w.size
    return W, A
