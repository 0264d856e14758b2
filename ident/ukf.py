"""Unscented Kalman filter estimation of beta and f_r (filterpy).

The state is augmented with the parameters,

    z = (theta, theta', beta, omega_0, offset[, c])

where theta obeys the free decay of `stability.pendulum_accel`

    theta'' = -2 beta theta' - c_q theta'|theta'| - c_c sign(theta') - omega_0^2 sin(theta),

integrated between samples by `stability.rk5_pendulum` (sub-stepped so that
omega_0 h <= 0.15), ``c`` being c_q (quadratic model) or c_c (Coulomb model),
and the measurement is theta + offset (the encoder's zero is not the hanging
position). The parameters are constants (no process noise), so the filter is
a recursive estimator whose final covariance approaches the Cramer-Rao bound
when the noise model is right. Two forward passes are made, the second
re-centred on the first's estimate of the initial state and parameters with
the original prior widths (an iterated filter), and the
Rauch-Tung-Striebel smoother (filterpy) gives the trajectory behind the
residuals.

References
----------
Julier and Uhlmann, Proc. IEEE 92, 401 (2004); Wan and van der Merwe,
"The unscented Kalman filter for nonlinear estimation", IEEE AS-SPCC (2000);
Sarkka, "Bayesian Filtering and Smoothing" (Cambridge, 2013), ch. 9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from stability import rk5_pendulum

__all__ = ["DAMPING_MODELS", "UKFFit", "ukf_fit", "OnlineEstimator", "propagate"]

DAMPING_MODELS = ("linear", "quadratic", "coulomb")

I_TH, I_OM, I_BETA, I_W0, I_OFF, I_C = range(6)


#: Most fifth-order steps per sample interval: more means the interval spans over 2000
#: periods, which no sampling of a swing resolves (a diverging filter's sigma point).
MAX_SUBSTEPS = 100_000


@numba.njit(cache=True)
def propagate(th, om, dt, beta, w0, cq, cc):
    """Advance the free pendulum by dt with fifth-order steps, omega_0 h <= 0.15.

    Returns
    -------
    (float, float)
        theta [rad], theta' [rad/s]; NaN when the step would take more than
        `MAX_SUBSTEPS` substeps (the interval spans thousands of periods).
    """
    steps = abs(w0) * dt / 0.15
    if not steps <= MAX_SUBSTEPS:  # NaN too
        return math.nan, math.nan
    n = max(1, int(math.ceil(steps)))
    h = dt / n
    w2 = w0 * w0
    for _ in range(n):
        th, om = rk5_pendulum(th, om, h, beta, cq, cc, w2, 0.0)
    return th, om


def _fx_factory(model: str):
    def fx(z, dt):
        out = z.copy()
        cq = z[I_C] if model == "quadratic" else 0.0
        cc = z[I_C] if model == "coulomb" else 0.0
        out[I_TH], out[I_OM] = propagate(z[I_TH], z[I_OM], dt, z[I_BETA], z[I_W0], cq, cc)
        return out

    return fx


def _hx(z):
    return np.array([z[I_TH] + z[I_OFF]])


@dataclass(frozen=True)
class UKFFit:
    """Result of `ukf_fit`.

    Attributes
    ----------
    model : str
        Damping model.
    x0 : ndarray, shape (dim,)
        Smoothed state at the first sample (theta, theta', beta, omega_0,
        offset[, c]).
    params : ndarray, shape (dim - 2,)
        beta [1/s], omega_0 [rad/s], offset [rad][, c].
    cov : ndarray, shape (dim - 2, dim - 2)
        Their covariance (final filtered).
    smoothed_theta : ndarray, shape (n,)
        Smoothed measured angle theta + offset [rad].
    residuals : ndarray, shape (n,)
        Data minus smoothed model [rad].
    log_likelihood : float
        Sum of the innovations' Gaussian log-densities (second pass).
    r_rad2 : float
        Measurement variance used [rad^2].
    """

    model: str
    x0: np.ndarray
    params: np.ndarray
    cov: np.ndarray
    smoothed_theta: np.ndarray
    residuals: np.ndarray
    log_likelihood: float
    r_rad2: float

    @property
    def n_params(self) -> int:
        """Free parameters of the fit: initial state, beta, omega_0, offset[, c]."""
        return self.x0.size


def _pass(t, y, z0, p0, r, model, sig=None, smooth=False):
    dim = z0.size
    pts = MerweScaledSigmaPoints(dim, alpha=1.0, beta=2.0, kappa=0.0)
    f = UnscentedKalmanFilter(dim, 1, float(t[1] - t[0]), _hx, _fx_factory(model), pts)
    f.x = z0.copy()
    f.P = p0.copy()
    f.Q = np.zeros((dim, dim))
    f.Q[I_TH, I_TH] = f.Q[I_OM, I_OM] = 1e-14
    f.R = np.array([[r]])
    xs = np.empty((t.size, dim))
    ps = np.empty((t.size, dim, dim))
    dts = np.diff(t, prepend=t[0])
    ll = 0.0
    for k in range(t.size):
        # filterpy needs a predict before every update (dt = 0: identity)
        f.predict(dt=dts[k])
        rk = r if sig is None else max(r, sig[k] ** 2)
        f.update(np.array([y[k]]), R=np.array([[rk]]))
        s = float(f.S[0, 0])
        nu = float(f.y[0])
        ll += -0.5 * (math.log(2 * math.pi * s) + nu * nu / s)
        xs[k] = f.x
        ps[k] = f.P
    out = {"x": xs, "P": ps, "ll": ll}
    if smooth:
        qs = [f.Q] * t.size
        xsm, psm, _ = f.rts_smoother(xs, ps, Qs=qs, dts=list(dts[1:]) + [dts[-1]])
        out["xs"] = xsm
        out["Ps"] = psm
    return out


def _prior(guess: dict, model: str, noise: float):
    amp = abs(guess["theta0"])
    w0 = guess["omega0"]
    beta = guess["beta"]
    z = [guess["theta0"], guess.get("omega_dot0", 0.0), beta, w0, guess["offset"]]
    sd = [
        3 * noise + 0.01 * amp,
        0.05 * w0 * amp + 10 * noise * w0,
        max(0.5 * beta, 0.05),
        0.01 * w0,
        5 * noise + 0.01 * amp,
    ]
    if model != "linear":
        z.append(guess.get("c", 0.0))
        scale = beta / max(amp * w0, 1e-6) if model == "quadratic" else beta * amp * w0
        sd.append(max(2.0 * scale, 1e-4))
    return np.array(z, float), np.diag(np.array(sd) ** 2)


def ukf_fit(
    t, y, guess: dict, *, model: str = "linear", noise_rad: float, sigma_rad=None, passes: int = 2
) -> UKFFit:
    """Fit one damping model to a prepared decay with the augmented UKF.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Times from the release [s].
    y : ndarray, shape (n,)
        Measured angle [rad].
    guess : dict
        theta0 (relative to offset) [rad], omega_dot0 [rad/s], beta [1/s],
        omega0 [rad/s], offset [rad], and c for the extra damping term.
    model : {"linear", "quadratic", "coulomb"}
    noise_rad : float
        Measurement noise standard deviation [rad].
    sigma_rad : ndarray, optional
        Per-sample uncertainties [rad] (the larger of it and noise_rad is used).
    passes : int
        Forward passes (the last is smoothed).

    Returns
    -------
    UKFFit
    """
    if model not in DAMPING_MODELS:
        raise ValueError(f"damping: expected one of {', '.join(DAMPING_MODELS)}, found {model!r}")
    r = float(noise_rad) ** 2
    z0, p0 = _prior(guess, model, noise_rad)
    out = None
    for k in range(passes):
        last = k == passes - 1
        # a diverging filter overflows inside filterpy; it ends as a ValueError
        # (NaN in the covariance) that the caller handles, not as stderr noise
        with np.errstate(over="ignore", invalid="ignore"):
            out = _pass(t, y, z0, p0, r, model, sigma_rad, smooth=last)
        if not last:
            # re-centre: smoothed initial state is not available in a pure
            # forward pass, so back-propagate the final parameters' estimate
            zf = out["x"][-1]
            z0 = z0.copy()
            z0[I_BETA:] = zf[I_BETA:]
    xs = out["xs"]
    smooth = xs[:, I_TH] + xs[:, I_OFF]
    params = out["x"][-1, I_BETA:]
    cov = out["P"][-1, I_BETA:, I_BETA:]
    return UKFFit(model, xs[0].copy(), params.copy(), cov.copy(), smooth, y - smooth, out["ll"], r)


class OnlineEstimator:
    """Follow a decay live: samples one at a time, estimates after each.

    Parameters
    ----------
    beta_guess : float
        Prior damping rate [1/s].
    f_guess_hz : float
        Prior natural frequency [Hz].
    noise_rad : float
        Measurement noise [rad].
    rel_width : float
        Prior relative width of omega_0 (beta's is 100 %).

    Notes
    -----
    The first sample sets the angle (the pendulum released at rest); the
    offset starts at 0 with a prior width of 0.1 rad. Estimates settle after
    two or three cycles.
    """

    def __init__(
        self,
        beta_guess: float = 0.45,
        f_guess_hz: float = 1.57,
        noise_rad: float = 1e-3,
        rel_width: float = 0.05,
    ):
        self.noise = float(noise_rad)
        self.beta_guess = float(beta_guess)
        self.w0_guess = 2 * math.pi * float(f_guess_hz)
        self.rel_width = float(rel_width)
        self._f = None
        self._t = None
        self.n = 0

    def update(self, t_s: float, theta_rad: float) -> None:
        """Feed one sample (time [s], angle [rad])."""
        if self._f is None:
            pts = MerweScaledSigmaPoints(5, alpha=1.0, beta=2.0, kappa=0.0)
            f = UnscentedKalmanFilter(5, 1, 0.01, _hx, _fx_factory("linear"), pts)
            f.x = np.array([theta_rad, 0.0, self.beta_guess, self.w0_guess, 0.0])
            f.P = np.diag(
                [
                    0.1**2 + self.noise**2,
                    (0.2 * self.w0_guess * abs(theta_rad)) ** 2 + 1e-6,
                    self.beta_guess**2 + 0.01,
                    (self.rel_width * self.w0_guess) ** 2,
                    0.1**2,
                ]
            )
            f.Q = np.zeros((5, 5))
            f.R = np.array([[self.noise**2]])
            self._f = f
            f.predict(dt=0.0)
        else:
            dt = t_s - self._t
            if not dt > 0:
                raise ValueError(f"t: expected increasing times, found {t_s!r} after {self._t!r}")
            self._f.predict(dt=dt)
        self._f.update(np.array([theta_rad]))
        self._t = t_s
        self.n += 1

    def estimate(self) -> dict:
        """Current beta [1/s], f_r [Hz] and their standard uncertainties."""
        if self._f is None:
            return {"beta": None, "beta_sigma": None, "f_r": None, "f_r_sigma": None, "n": 0}
        x, p = self._f.x, self._f.P
        return {
            "beta": float(x[I_BETA]),
            "beta_sigma": float(math.sqrt(p[I_BETA, I_BETA])),
            "f_r": float(x[I_W0] / (2 * math.pi)),
            "f_r_sigma": float(math.sqrt(p[I_W0, I_W0]) / (2 * math.pi)),
            "n": self.n,
        }
