"""Classical estimates of a free decay: first guesses and cross-checks.

* `peak_exponential`: the paper's method, an exponential A exp(-beta t)
  fitted to the peak amplitudes (scipy.optimize.curve_fit);
* `log_decrement`: the logarithmic decrement between successive extrema;
* `frequency_guess`: omega_0 from the mean half-period of the extrema,
  corrected for amplitude (exact pendulum period, complete elliptic integral
  K) and for damping (omega_0^2 = omega_d^2 + beta^2);
* `ode_least_squares`: a least-squares fit of the solution of the ODE of
  `stability.pendulum_accel` to the data (scipy.optimize.least_squares,
  covariance s^2 (J^T J)^-1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy.optimize import curve_fit, least_squares
from scipy.special import ellipk

from .prepare import PreparedDecay
from .ukf import propagate

__all__ = [
    "Estimate",
    "peak_exponential",
    "log_decrement",
    "frequency_guess",
    "ode_least_squares",
    "simulate_decay",
]


@dataclass(frozen=True)
class Estimate:
    """One method's estimate.

    Attributes
    ----------
    method : str
    beta, beta_sigma : float or None
        [1/s].
    f_r, f_r_sigma : float or None
        Undamped small-amplitude natural frequency and its uncertainty [Hz].
    extra : dict
        Method-specific values (JSON-able).
    """

    method: str
    beta: float | None
    beta_sigma: float | None
    f_r: float | None = None
    f_r_sigma: float | None = None
    extra: dict | None = None

    def to_dict(self) -> dict:
        """Plain dict."""
        return {
            "method": self.method,
            "beta": self.beta,
            "beta_sigma": self.beta_sigma,
            "f_r": self.f_r,
            "f_r_sigma": self.f_r_sigma,
            **(self.extra or {}),
        }


def peak_exponential(prep: PreparedDecay) -> Estimate:
    """The paper's method: A exp(-beta t) fitted to the peak amplitudes."""
    t, a = prep.peak_t_s, prep.peak_amp_rad

    def model(tt, a0, b):
        return a0 * np.exp(-b * tt)

    b0 = log_decrement(prep).beta or 0.1
    popt, pcov = curve_fit(model, t, a, p0=(a[0], b0), maxfev=10000)
    return Estimate(
        "peak_exponential",
        float(popt[1]),
        float(math.sqrt(pcov[1, 1])),
        extra={"peaks": int(t.size)},
    )


def log_decrement(prep: PreparedDecay) -> Estimate:
    """beta from ln(A_k / A_{k+1}) / (t_{k+1} - t_k) over successive extrema."""
    t, a = prep.peak_t_s, prep.peak_amp_rad
    keep = a > 0  # an extremum on the offset (a quantised tail) has no logarithm
    t, a = t[keep], a[keep]
    r = np.log(a[:-1] / a[1:]) / np.diff(t)
    n = r.size
    sig = float(np.std(r, ddof=1) / math.sqrt(n)) if n > 1 else None
    return Estimate(
        "log_decrement",
        float(np.mean(r)),
        sig,
        extra={"delta_per_cycle": float(2 * np.mean(np.log(a[:-1] / a[1:])))},
    )


def frequency_guess(prep: PreparedDecay, beta: float) -> float:
    """omega_0 [rad/s] from the extrema's spacing, amplitude- and damping-corrected."""
    t, a = prep.peak_t_s, prep.peak_amp_rad
    half = np.diff(t)
    amp = 0.5 * (a[:-1] + a[1:])
    if prep.peak_gap_after is not None and np.any(~prep.peak_gap_after):
        keep = ~prep.peak_gap_after  # a half-period across a gap in time is not one
        half, amp = half[keep], amp[keep]
    # exact period of a pendulum of amplitude A: T0 (2 / pi) K(sin^2(A / 2))
    corr = (2 / math.pi) * ellipk(np.sin(np.minimum(amp, 3.0) / 2) ** 2)
    wd = math.pi / float(np.mean(half / corr))
    return math.sqrt(wd * wd + beta * beta)


@numba.njit(cache=True)
def _simulate(t, th0, om0, beta, w0, cq, cc, out):
    th = th0
    om = om0
    out[0] = th
    for k in range(1, t.size):
        th, om = propagate(th, om, t[k] - t[k - 1], beta, w0, cq, cc)
        out[k] = th


def simulate_decay(t, theta0, omega_dot0, beta, omega0, cq=0.0, cc=0.0) -> np.ndarray:
    """The model's free decay theta(t) [rad] from (theta0, theta'0) at t[0]."""
    out = np.empty(len(t))
    _simulate(
        np.asarray(t, float),
        float(theta0),
        float(omega_dot0),
        float(beta),
        float(omega0),
        float(cq),
        float(cc),
        out,
    )
    return out


def ode_least_squares(prep: PreparedDecay, guess: dict, model: str = "linear") -> Estimate:
    """Least-squares fit of the ODE's solution to the decay.

    Parameters: theta0, theta'0, beta, omega_0, offset (and c for the
    quadratic or Coulomb model). Covariance s^2 (J^T J)^-1 with s^2 the
    residual variance.
    """
    t, y = prep.t_s, prep.theta_rad
    x0 = [
        guess["theta0"],
        guess.get("omega_dot0", 0.0),
        guess["beta"],
        guess["omega0"],
        guess["offset"],
    ]
    if model != "linear":
        x0.append(guess.get("c", 0.0))

    def resid(p):
        cq = p[5] if model == "quadratic" else 0.0
        cc = p[5] if model == "coulomb" else 0.0
        return simulate_decay(t, p[0], p[1], p[2], p[3], cq, cc) + p[4] - y

    sol = least_squares(resid, np.array(x0, float), x_scale="jac", method="lm")
    j = sol.jac
    dof = max(1, y.size - len(x0))
    s2 = float(sol.fun @ sol.fun) / dof
    try:
        cov = np.linalg.inv(j.T @ j) * s2
    except np.linalg.LinAlgError:
        cov = np.full((len(x0), len(x0)), np.nan)
    b, w0 = sol.x[2], sol.x[3]
    return Estimate(
        "ode_least_squares",
        float(b),
        float(math.sqrt(cov[2, 2])),
        float(w0 / (2 * math.pi)),
        float(math.sqrt(cov[3, 3]) / (2 * math.pi)),
        extra={
            "model": model,
            "residual_rms_rad": float(math.sqrt(s2)),
            "offset_rad": float(sol.x[4]),
            "c": float(sol.x[5]) if model != "linear" else None,
            # the fitted initial state, so that the fit's solution can be redrawn
            # (`simulate_decay`) and its residuals shown beside the smoother's
            "theta0_rad": float(sol.x[0]),
            "omega_dot0_rad_s": float(sol.x[1]),
        },
    )
