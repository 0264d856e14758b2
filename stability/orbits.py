"""Periodic orbits of the continuous model (eqs. 3, 4) by shooting, with their stability.

`periodic_orbit` starts from the critical eigenvector scaled to a guessed
amplitude and solves for the orbit through the section theta' = 0; its
Floquet multipliers say whether it is stable (the branch l1 predicts near
an edge, `stability.criticality`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PeriodicOrbit", "periodic_orbit"]


@dataclass(frozen=True)
class PeriodicOrbit:
    """A periodic orbit of eqs. (3)/(4) found by shooting.

    Attributes
    ----------
    period_s : float
    x0 : ndarray, shape (4,)
        A point of the orbit on the section theta' = 0, theta > 0.
    amplitude_rad : float
        max |theta| over the orbit [rad].
    floquet : ndarray, shape (4,)
        Floquet multipliers (one is 1); the orbit is stable when the other
        three lie inside the unit circle.
    """

    period_s: float
    x0: np.ndarray
    amplitude_rad: float
    floquet: np.ndarray

    @property
    def stable(self) -> bool:
        """True when every multiplier except the trivial one has modulus < 1."""
        m = np.sort(np.abs(self.floquet))
        return bool(m[-2] < 1.0) if abs(m[-1] - 1.0) < 1e-3 else bool(m[-1] < 1.0)


def periodic_orbit(params, amplitude_guess: float, *, rtol=1e-11) -> PeriodicOrbit:
    """Shoot for the periodic orbit of eqs. (3)/(4) near a given theta-amplitude.

    The initial guess is the critical eigenvector of the linearisation
    scaled to ``amplitude_guess``, started at its theta maximum; Newton
    (`scipy.optimize.root`, hybr) solves x(T; x0) = x0 in the unknowns
    (theta, phi, phi', T) with theta' = 0 fixed (the phase condition).

    Parameters
    ----------
    params : LoopParameters
        wbar, a_v, a_r, beta_v, f_r and the real pendulum's linear damping.
    amplitude_guess : float
        Expected max |theta| [rad].
    rtol : float
        Tolerance of the integration (solve_ivp, DOP853).

    Returns
    -------
    PeriodicOrbit

    Raises
    ------
    RuntimeError
        When the shooting does not converge.
    """
    from scipy.integrate import solve_ivp
    from scipy.optimize import root

    from .equations import linear_state_matrix, nonlinear_rhs

    a = linear_state_matrix(params)
    lam, vr = np.linalg.eig(a)
    k = int(np.argmax(np.where(lam.imag > 0, lam.real, -np.inf)))
    q = vr[:, k] / vr[0, k]
    # theta = Re(q e^{i w t}) A: at t = 0 theta is maximal (q_theta = 1 real), theta' = 0.
    x_guess = np.real(q) * amplitude_guess
    t_guess = 2 * math.pi / lam[k].imag

    def rhs(t, y):
        return nonlinear_rhs(t, y, params)

    def flow(x0, t):
        sol = solve_ivp(rhs, (0.0, t), x0, method="DOP853", rtol=rtol, atol=1e-13)
        return sol.y[:, -1]

    def resid(z):
        x0 = np.array([z[0], 0.0, z[1], z[2]])
        return (flow(x0, z[3]) - x0)[[0, 1, 2, 3]]

    z0 = np.array([x_guess[0], x_guess[2], x_guess[3], t_guess])

    def fun(z):
        r = resid(z)
        return r

    sol = root(lambda z: fun(z), z0, method="lm", options={"xtol": 1e-13, "ftol": 1e-13})
    if not sol.success or np.max(np.abs(fun(sol.x))) > 1e-8 * max(1.0, abs(z0[0])):
        raise RuntimeError(f"shooting did not converge: {sol.message}")
    z = sol.x
    x0 = np.array([z[0], 0.0, z[1], z[2]])
    period = float(z[3])
    ts = np.linspace(0.0, period, 2001)
    traj = solve_ivp(rhs, (0.0, period), x0, method="DOP853", rtol=rtol, atol=1e-13, t_eval=ts)
    amp = float(np.max(np.abs(traj.y[0])))
    # monodromy by finite differences of the flow
    mono = np.empty((4, 4))
    e = 1e-6 * max(amp, 1e-3)
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = e
        mono[:, j] = (flow(x0 + dx, period) - flow(x0 - dx, period)) / (2 * e)
    return PeriodicOrbit(period, x0, amp, np.linalg.eigvals(mono))
