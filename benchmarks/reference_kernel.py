"""The plain reference kernel of the sweep benchmarks: the loop, one point at a time.

The loop of `stability.step` (eq. 2 second differences, the Cash-Karp
fifth-order step of eqs. 1 and 3 with the forcing held, virtual pendulum
first) written as plainly as it can be: numba, parallel over points
(``prange``), the C library's ``sin`` and ``cos``, scalars in registers, no
classifier beyond X = max |theta| for t >= 25 s. It is the bar the batch
engine is measured against in the same benchmark run, and the libm
reference of tests/test_step.py (the step's own `stability.sincos` against
the C library on the paper's Fig. 2 runs).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["reference_X"]

A21 = 1 / 5
A31, A32 = 3 / 40, 9 / 40
A41, A42, A43 = 3 / 10, -9 / 10, 6 / 5
A51, A52, A53, A54 = -11 / 54, 5 / 2, -70 / 27, 35 / 27
A61, A62, A63, A64, A65 = 1631 / 55296, 175 / 512, 575 / 13824, 44275 / 110592, 253 / 4096
B1, B3, B4, B6 = 37 / 378, 250 / 621, 125 / 594, 512 / 1771


@numba.njit(cache=True, inline="always")
def _acc(x, v, beta, om2, f):
    return -2.0 * beta * v - om2 * math.sin(x) - f * math.cos(x)


@numba.njit(cache=True, inline="always")
def _rk(x, v, h, beta, om2, f):
    k1v = _acc(x, v, beta, om2, f)
    x2 = x + h * (A21 * v)
    v2 = v + h * (A21 * k1v)
    k2v = _acc(x2, v2, beta, om2, f)
    x3 = x + h * (A31 * v + A32 * v2)
    v3 = v + h * (A31 * k1v + A32 * k2v)
    k3v = _acc(x3, v3, beta, om2, f)
    x4 = x + h * (A41 * v + A42 * v2 + A43 * v3)
    v4 = v + h * (A41 * k1v + A42 * k2v + A43 * k3v)
    k4v = _acc(x4, v4, beta, om2, f)
    x5 = x + h * (A51 * v + A52 * v2 + A53 * v3 + A54 * v4)
    v5 = v + h * (A51 * k1v + A52 * k2v + A53 * k3v + A54 * k4v)
    k5v = _acc(x5, v5, beta, om2, f)
    x6 = x + h * (A61 * v + A62 * v2 + A63 * v3 + A64 * v4 + A65 * v5)
    v6 = v + h * (A61 * k1v + A62 * k2v + A63 * k3v + A64 * k4v + A65 * k5v)
    k6v = _acc(x6, v6, beta, om2, f)
    return (
        x + h * (B1 * v + B3 * v3 + B4 * v4 + B6 * v6),
        v + h * (B1 * k1v + B3 * k3v + B4 * k4v + B6 * k6v),
    )


@numba.njit(cache=True, parallel=True)
def _kernel(wbar, abar, n_steps, dt, beta, omega0, phi0, t_from, out):
    for k in numba.prange(wbar.size):
        om2v = (wbar[k] * omega0) ** 2
        om2r = omega0 * omega0
        a = abar[k]
        ph, phd, th, thd = phi0, 0.0, 0.0, 0.0
        th1 = th2 = 0.0
        dr1 = dr2 = phi0
        xmax = 0.0
        for n in range(n_steps):
            fv = (th - 2.0 * th1 + th2) / (dt * dt)
            th2, th1 = th1, th
            if n * dt >= t_from - 1e-9:
                xmax = max(xmax, abs(th))
            ph, phd = _rk(ph, phd, dt, beta, om2v, a * fv)
            fr = (ph - 2.0 * dr1 + dr2) / (dt * dt)
            dr2, dr1 = dr1, ph
            th, thd = _rk(th, thd, dt, beta, om2r, -a * fr)
        out[k] = xmax


def reference_X(wbar, abar, n_steps, dt=0.035, beta=0.45, f_r=1.57, phi0=0.3, t_from=25.0):
    """X = max |theta_n| over n dt >= t_from [rad] of the coupled loop at each (wbar, abar).

    a_v = a_r = abar, equal linear damping, no delay: the paper's loop.

    Parameters
    ----------
    wbar, abar : array_like, shape (N,)
    n_steps : int
    dt, beta, f_r, phi0, t_from : float
        [s], [1/s], [Hz], [rad], [s].

    Returns
    -------
    ndarray, shape (N,)
    """
    w = np.ascontiguousarray(wbar, dtype=float)
    a = np.ascontiguousarray(abar, dtype=float)
    out = np.empty(w.size)
    _kernel(w, a, int(n_steps), dt, beta, 2.0 * math.pi * f_r, phi0, t_from, out)
    return out
