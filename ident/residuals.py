"""Diagnostics of a fit's residuals: are they white, and how much do their correlations weigh?

`ljung_box` tests the residuals for whiteness (a small p: the model misses
dynamics); `residual_inflation` is the factor by which AR(1)-correlated
residuals widen the fitted parameters' sigmas. `ident.fit` uses both.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

__all__ = ["ljung_box", "residual_inflation"]


def ljung_box(res: np.ndarray, lags: int = 10) -> float:
    """p-value of the Ljung-Box test of whiteness of residuals."""
    x = np.asarray(res, float) - np.mean(res)
    n = x.size
    lags = max(1, min(lags, n // 5))
    c0 = float(x @ x)
    q = 0.0
    for k in range(1, lags + 1):
        rk = float(x[:-k] @ x[k:]) / c0
        q += rk * rk / (n - k)
    q *= n * (n + 2)
    return float(stats.chi2.sf(q, lags))


def _lag1(res) -> float:
    x = np.asarray(res, float) - np.mean(res)
    return float(x[:-1] @ x[1:] / (x @ x))


def residual_inflation(res, omega0_rad_s: float, dt_s: float) -> float:
    r"""Factor on the filter's sigmas for residuals correlated like AR(1) noise.

    The estimates of beta and omega_0 are weighted sums of the residuals with
    weights that oscillate at omega_0 (the sensitivities d theta / d beta and
    d theta / d omega_0 are t e^{-beta t} times a sinusoid), so their variance
    scales with the residuals' spectral density at omega_0, not at zero
    frequency. For AR(1) residuals with lag-1 correlation r1 at the sample
    interval dt, the density at omega_0 relative to white noise of the same
    variance is

    .. math::

        s^2 = \frac{1 - r_1^2}{1 - 2 r_1 \cos(\omega_0\,\Delta t) + r_1^2}

    (the factor sqrt((1 + r1) / (1 - r1)) is its value at zero frequency,
    that of a mean; Box, Jenkins and Reinsel, Time Series Analysis, the AR(1)
    spectrum). Floored at 1: correlation never shrinks the sigmas.

    Parameters
    ----------
    res : array_like
        Residuals [rad].
    omega0_rad_s : float
        Angular frequency of the oscillation [rad/s].
    dt_s : float
        Sample interval of the residuals [s].

    Returns
    -------
    float
        s >= 1.
    """
    r1 = _lag1(res)
    if not (0 < r1 < 0.9999) or not (omega0_rad_s > 0 and dt_s > 0):
        return 1.0
    s2 = (1 - r1 * r1) / (1 - 2 * r1 * math.cos(omega0_rad_s * dt_s) + r1 * r1)
    return math.sqrt(max(s2, 1.0))
