"""The continuous-time equations of motion of the coupled pair.

With f_v = theta and f_r = phi (the paper's instantaneous coupling in the
limit dt -> 0), eqs. (3) and (4) become the implicit pair

.. math::
    \\ddot\\theta + 2\\beta_r\\dot\\theta + \\omega_0^2\\sin\\theta
    - a_r\\ddot\\phi\\cos\\theta = 0,
    \\qquad
    \\ddot\\phi + 2\\beta_v\\dot\\phi + \\bar\\omega^2\\omega_0^2\\sin\\phi
    + a_v\\ddot\\theta\\cos\\phi = 0,

solved here for the two accelerations (a 2x2 linear system). The
single-pendulum acceleration is `stability.step.pendulum_accel`, the same
function the loop step integrates; the linearisation (5), (6) comes from the
symbolic system matrix of `stability.symbolic`.
"""

from __future__ import annotations

import functools

import numpy as np

from .params import LoopParameters
from .step import pendulum_accel

__all__ = ["nonlinear_rhs", "linear_state_matrix", "numeric_linearisation"]


def nonlinear_rhs(t: float, y, params: LoopParameters) -> np.ndarray:
    """Right-hand side of eqs. (3)/(4) with continuous coupling, for solve_ivp.

    Parameters
    ----------
    t : float
        Time [s] (unused: the system is autonomous).
    y : array_like, shape (4,)
        (theta [rad], theta' [rad/s], phi [rad], phi' [rad/s]).
    params : LoopParameters
        Uses wbar, a_v, a_r, beta_v, f_r and the real pendulum's damping model.

    Returns
    -------
    ndarray, shape (4,)
        (theta', theta'', phi', phi'').
    """
    th, thd, ph, phd = (float(v) for v in y)
    w0 = params.omega0
    dm = params.damping_r
    fr = pendulum_accel(
        th, thd, dm.beta_per_s, dm.quadratic_per_rad, dm.coulomb_rad_per_s2, w0 * w0, 0.0
    )
    fv = pendulum_accel(ph, phd, params.beta_v_per_s, 0.0, 0.0, (params.wbar * w0) ** 2, 0.0)
    # theta'' - a_r cos(theta) phi'' = fr ; a_v cos(phi) theta'' + phi'' = fv
    ct, cp = np.cos(th), np.cos(ph)
    det = 1.0 + params.a_r * params.a_v * ct * cp
    thdd = (fr + params.a_r * ct * fv) / det
    phdd = (fv - params.a_v * cp * fr) / det
    return np.array([thd, thdd, phd, phdd])


@functools.lru_cache(maxsize=1)
def _mck():
    import sympy as sp  # imported where used: it costs a second at start-up

    from .symbolic import SYMBOLS, derive

    d = derive()
    m = d.system_matrix
    s = SYMBOLS["s"]
    parts = [m.applyfunc(lambda e, k=k: sp.Poly(e, s).coeff_monomial(s**k)) for k in (2, 1, 0)]
    args = (
        SYMBOLS["wbar"],
        SYMBOLS["a_v"],
        SYMBOLS["a_r"],
        SYMBOLS["beta_v"],
        SYMBOLS["beta_r"],
        SYMBOLS["omega_0"],
    )
    return sp.lambdify(args, parts, "numpy")


def linear_state_matrix(params: LoopParameters) -> np.ndarray:
    """State matrix of the linearised eqs. (5), (6) in (theta, theta', phi, phi').

    M q'' + C q' + K q = 0 with q = (theta, phi), M, C, K read off the
    symbolic system matrix; returns A with x' = A x.

    Returns
    -------
    ndarray, shape (4, 4)
    """
    m, c, k = (
        np.array(x, dtype=float)
        for x in _mck()(
            params.wbar,
            params.a_v,
            params.a_r,
            params.beta_v_per_s,
            params.beta_r_per_s,
            params.omega0,
        )
    )
    minv = np.linalg.inv(m)
    a_q = np.zeros((4, 4))
    # reorder to (theta, theta', phi, phi')
    kk = -minv @ k
    cc = -minv @ c
    for i in range(2):
        a_q[2 * i, 2 * i + 1] = 1.0
        for j in range(2):
            a_q[2 * i + 1, 2 * j] = kk[i, j]
            a_q[2 * i + 1, 2 * j + 1] = cc[i, j]
    return a_q


def numeric_linearisation(params: LoopParameters, h: float = 1e-6) -> np.ndarray:
    """Jacobian of `nonlinear_rhs` at rest by central differences.

    An independent check of `linear_state_matrix` and the symbolic quartic.

    Returns
    -------
    ndarray, shape (4, 4)
    """
    jac = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        jac[:, j] = (nonlinear_rhs(0.0, e, params) - nonlinear_rhs(0.0, -e, params)) / (2 * h)
    return jac
