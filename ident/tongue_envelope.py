"""What a growth run's envelope measures: the cubic terms' shift and the noise's wander.

The classifier's growth rate is the least-squares slope of ln A over its
last blocks (A the half peak-to-peak of theta in a block). Of a run started
near rest the likelihood (`ident.tongue_model`) predicts it from the rest
state's rate sigma = ln(rho(M)) / dt; two things of the loop itself stand
between them, both taken from the step code:

* the cubic terms: near the edge the amplitude obeys the normal form, d ln
  A / dt = sigma + c A^2 (`landau_shift`), so that a run that has grown
  measures less than sigma;
* the measurement noise: it kicks the critical mode every step
  (`noise_kick`), and ln A walks at random about its trend; the slope of a
  random walk scatters far more than its residuals say (`wander_variance`);
* and it lifts every block's amplitude (the half peak-to-peak of a noisy
  swing is the swing's plus the noise's excess), so that a run measures its
  rate compressed towards zero, the more the smaller it is
  (`noise_compression`).

Reference: Yu. A. Kuznetsov, Elements of Applied Bifurcation Theory, 3rd
ed., Springer 2004, eq. (4.22) (the Neimark-Sacker normal form);
`stability.sampled_hopf` for l1 of the sampled map.
"""

from __future__ import annotations

import numpy as np

from stability import PAPER
from stability.model import ModelParameters, split_couplings
from stability.step import (
    STATE_TH,
    loop_jacobian,
    parameter_vectors,
    real_step,
    state_size,
    virtual_step,
)

from .tongue_data import GROWTH_FIT_BLOCKS

__all__ = [
    "NOISE_EXCESS",
    "landau_shift",
    "noise_compression",
    "noise_kick",
    "true_lever",
    "wander_variance",
]

#: the noise's excess in the envelope over the paper's X, in standard deviations of the
#: measurement noise (`noise_compression`): the least-squares c of g = (1 - c sigma / X) g_model,
#: g_model = ln(rho) / dt + `landau_shift`, weighted by 1 / (se^2 + `wander_variance` + (2e-3
#: 1/s)^2), over 268 decaying sim runs (X above 6 sigma, measured rate below 0): 2.53 +- 0.31;
#: at noise 1, 2 and 4 mrad alone 2.44, 2.39 and 2.79 (4096 counts; f_r 1.55 Hz, beta 0.35 1/s,
#: the lever a_r = 1, abar 0.25 and 0.4, 0.003-0.03 outside either edge, six seeds). Runs of
#: another truth (f_r 1.60 Hz, beta 0.60 1/s, latency 1) gave 2.49 +- 0.48 at 2 mrad and 2.78
#: +- 0.50 at 3 mrad
NOISE_EXCESS = 2.5


def true_lever(abar_nominal, scale=1.0, a_v=None, a_r=None):
    """(a_v, a_r) of runs on the true axes: a_v as the experimenter set it, a_r the lever's.

    The nominal split is the toolkit's (`stability.model.split_couplings`):
    the given a_v, or a_v = abar^2 / a_r with the nominal lever a_r, or
    a_v = a_r = abar; the lever's true a_r is its nominal one times the
    scale s, so that the true abar^2 = a_v a_r = s abar_nominal^2. The
    linear edges depend on abar alone, the cubic coefficient and the noise's
    kick of the critical mode on the split (the virtual pendulum's share of
    the motion grows with a_v).

    Parameters
    ----------
    abar_nominal : array_like
        sqrt(a_v a_r_nominal) of each run.
    scale : float
        a_r true over nominal.
    a_v, a_r : float, optional
        The nominal lever (`ident.TongueData.a_v`, ``a_r``).

    Returns
    -------
    (ndarray, ndarray)
    """
    a = np.atleast_1d(np.asarray(abar_nominal, float))
    if a_v is not None:
        av = np.full(a.shape, float(a_v))
        ar = np.divide(a**2, av, out=np.zeros(a.shape), where=av > 0)
    else:
        av, ar = split_couplings(a, a_r)
    return av, ar * float(scale)


def _window_a2(x, g, f_r_nominal):
    """Mean of A^2 over the growth fit's window [rad^2], from X and the measured rate.

    The envelope A(t) = X exp(g (t - t_X)) with t_X the time of X: the end
    of the run (t_e = `PAPER.duration_s`) when growing (g >= 0), the start
    of X's window (`PAPER.x_from_s`) when decaying; the window is the last
    n T seconds, n = `GROWTH_FIT_BLOCKS` blocks of T = max(1 s, 1.5 /
    f_nom) (`ident.tongue_data.growth_se`). Its mean:

        <A^2> = X^2 exp(2 g (t_0 - t_X)) (exp(2 g L) - 1) / (2 g L),

    t_0 = t_e - L the window's start, L = n T (X^2 exp(2 g (t_0 - t_X)) for
    g = 0).
    """
    x = np.nan_to_num(np.asarray(x, float))
    g = np.nan_to_num(np.asarray(g, float))
    L = GROWTH_FIT_BLOCKS * max(1.0, 1.5 / f_r_nominal)
    t_e = PAPER.duration_s
    t0 = t_e - L
    t_x = np.where(g >= 0, t_e, PAPER.x_from_s)
    z = 2.0 * g * L
    mean = np.where(np.abs(z) > 1e-9, np.expm1(z) / np.where(np.abs(z) > 1e-9, z, 1.0), 1.0)
    return x**2 * np.exp(2.0 * g * (t0 - t_x)) * mean


def landau_shift(c, x, g, f_r_nominal):
    """The cubic terms' shift of a measured growth rate [1/s]: c <A^2>.

    Near the edge the loop map's normal form (Kuznetsov, Elements of Applied
    Bifurcation Theory, 3rd ed., Springer 2004, eq. (4.22); the equivalent
    continuous coefficient l1 of `stability.sampled_hopf`) gives z' = (sigma
    + i omega) z + omega l1 z |z|^2 with theta = 2 Re z, so that the envelope
    A = 2 |z| grows at

        d ln A / dt = sigma + c A^2,        c = omega l1 / 4   [1/(s rad^2)],

    sigma = ln(rho(M)) / dt the rest state's rate; the slope the classifier
    fits is sigma + c <A^2>, the mean of A^2 over its window (`_window_a2`,
    from the run's X and measured rate). l1 < 0 (a soft onset): the run
    measures less than sigma, the more the larger it is.

    Parameters
    ----------
    c : array_like
        omega l1 / 4 at the run's edge [1/(s rad^2)].
    x, g : array_like
        The run's X [rad] and measured growth rate [1/s].
    f_r_nominal : float
        [Hz] (the classifier's block length).
    """
    return np.asarray(c, float) * _window_a2(x, g, f_r_nominal)


def noise_compression(x, noise_rad) -> np.ndarray:
    """The factor by which the measurement noise compresses a decaying run's measured rate.

    The classifier's envelope is the half peak-to-peak amplitude of the
    measured angle in blocks of about a second; with noise of standard
    deviation sigma each block's amplitude is the swing's a plus the noise's
    excess delta (its largest samples near the swing's peaks), so that the
    fitted slope is

        d ln(a + delta) / dt = g a / (a + delta) = g (1 - delta / A),

    A = a + delta the measured amplitude. Taking delta / A = c sigma / X,
    X the run's max |theta| after 25 s (the paper's measure, the one
    amplitude every record keeps) and c = `NOISE_EXCESS` measured:

        kappa = max(0, 1 - c sigma / X).

    Without noise it is 1: noise-free decays of X 0.012-0.05 rad measure
    0.95-1.04 of the model's rate (sim backend, 4096 counts), those with
    noise 2 mrad 0.66 at X 0.012-0.02 rad and 0.81 at 0.02-0.03 rad. The
    likelihood applies it to decaying runs (measured rate below 0), whose X
    is their amplitude at the window's start, above the envelope the rate
    is fitted on; a growing run's X is at the end, and c was not measured
    there (it is taken as 1).

    Parameters
    ----------
    x : array_like
        The runs' X [rad].
    noise_rad : float or None
        The measurement noise's standard deviation [rad] (None or 0: none).

    Returns
    -------
    ndarray
        kappa (1 where X is not finite or positive).
    """
    x = np.asarray(x, float)
    if not noise_rad:
        return np.ones(x.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        k = 1.0 - NOISE_EXCESS * float(noise_rad) / x
    return np.where(np.isfinite(x) & (x > 0), np.clip(k, 0.0, 1.0), 1.0)


def noise_kick(wbar, a_v, a_r, beta_v, f_r, dt, delay, beta_r) -> np.ndarray:
    """|p^H b|^2 of the critical mode at points of the sampled edge (dimensionless).

    The measured angle theta_n + nu_n (nu the measurement noise) drives the
    virtual pendulum through its second difference (eq. (2)); to first order
    the loop map is x_{n+1} = M x_n + b nu_n, M the step's Jacobian at rest
    (`stability.step.loop_jacobian`) and b the derivative of one step
    (`stability.step.virtual_step` then `real_step`) in the measured angle
    alone, by central differences. The critical mode's amplitude z = p^H x
    (M q = mu q, |mu| largest with Im mu > 0, q's theta component 1,
    M^T p = conj(mu) p, <p, q> = 1, so that theta = 2 Re z) receives the
    kick p^H b nu_n each step.

    Parameters
    ----------
    wbar, a_v, a_r : array_like, shape (n,)
        Points on the sampled edge (true axes) and the lever.
    beta_v, f_r, dt : float
        [1/s], [Hz], [s].
    delay : int
        [steps].
    beta_r : float
        [1/s].

    Returns
    -------
    ndarray, shape (n,)
    """
    model = ModelParameters.from_rates(beta_v, f_r, dt, int(delay), "state", beta_r)
    ps = parameter_vectors(model.at(), np.ravel(wbar), np.ravel(a_v), np.ravel(a_r))
    ns = state_size(int(delay))
    out = np.empty(ps.shape[0])
    h = 1e-7
    for i, p in enumerate(ps):
        M = loop_jacobian(p, ns)
        xs = []
        for sgn in (1.0, -1.0):
            x = np.zeros(ns)
            drive, _fv = virtual_step(x, p, sgn * h)
            real_step(x, p, drive)
            xs.append(x)
        b = (xs[0] - xs[1]) / (2 * h)
        lam, vr = np.linalg.eig(M)
        k = int(np.argmax(np.where(lam.imag > 0, np.abs(lam), -np.inf)))
        q = vr[:, k] / vr[STATE_TH, k]
        lt, vl = np.linalg.eig(M.T)
        pl = vl[:, int(np.argmin(np.abs(lt - np.conj(lam[k]))))]
        pl = pl / np.conj(np.vdot(pl, q))
        out[i] = abs(np.vdot(pl, b)) ** 2
    return out


def wander_variance(kick, sigma, a2, dt, f_r_nominal):
    """Variance of a measured growth rate from the noise-driven wander of the envelope [1/s^2].

    The kicks p^H b nu_n (`noise_kick`, nu of standard deviation sigma) move
    |z| = A / 2 at random: across the phase, ln A takes a step of variance
    E|p^H b nu|^2 / (2 |z|^2) = 2 k sigma^2 / A^2 a loop step, a random walk
    of diffusion D = 2 k sigma^2 / (A^2 dt) [1/s] whose least-squares slope
    over the classifier's block times t_i (n = `GROWTH_FIT_BLOCKS` blocks of
    T = max(1 s, 1.5 / f_nom)) has the variance

        var g = D sum_ij c_i c_j min(t_i, t_j),   c_i = (t_i - t_mean) / S_tt.

    Its residuals about the fitted line are smooth, so the classifier's SE
    (from the residuals) leaves most of it out; A^2 is the window's mean
    (`_window_a2`). Exact for a neutral mode (at the edge); within e^(2|g|L)
    of it for a growing or decaying one.
    """
    n, T = GROWTH_FIT_BLOCKS, max(1.0, 1.5 / f_r_nominal)
    t = T * np.arange(1, n + 1)
    c = (t - t.mean()) / np.sum((t - t.mean()) ** 2)
    form = float(c @ np.minimum.outer(t, t) @ c)
    a2 = np.asarray(a2, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        D = 2.0 * np.asarray(kick, float) * sigma**2 / (np.where(a2 > 0, a2, np.nan) * dt)
    return D * form
