"""The loop step of the rig: the one definition that the rig runs, the batch
engine compiles and the sampled-data theory linearises.

Order of operations at step n (the paper, text around eq. 2):

1. take theta_n (measured, or the simulated real pendulum's position);
2. f''_{v,n} = (theta_n - 2 theta_{n-1} + theta_{n-2}) / dt^2      (eq. 2);
3. advance the virtual pendulum, eq. (1), one dt with a fifth-order
   Runge-Kutta step, f''_v held, giving phi_n;
4. drive_n = phi_{n - d}  (d = output delay in whole steps, default 0);
5. (simulation only) f''_{r,n} = (drive_n - 2 drive_{n-1} + drive_{n-2}) / dt^2
   and the real pendulum, eq. (3), advances one dt, f''_r held.

Both pendula carry their own velocity in the integrator state. With the
"difference" velocity mode the simulated real pendulum's velocity is instead
reset to (theta_n - theta_{n-1}) / dt before each step (the literal reading
of "the velocity is calculated using the position at the previous time
step"; see the errata in docs/theory.md).

Histories at the start: theta_{-1} = theta_{-2} = 0, phi_{-1} = phi_{-2} =
phi_0, both pendula at rest.

Everything here is numba-compiled over plain floats and float64 arrays, with
no fastmath, so that one call gives the same bits wherever it is made.
Compiled functions called from Python return floats or write into arrays they
are given: a cached compiled function that returns a new array to Python can
fail to box it once another cached function that inlines it has been loaded
(numba's "NRT_adapt_ndarray_to_python: descr is NULL").

State vector layout (`STATE_*` indices), length ``STATE_SIZE + delay``:

=========  ==========================================================
PHI, PHID  virtual pendulum angle [rad] and angular velocity [rad/s]
TH, THD    simulated real pendulum angle [rad] and velocity [rad/s]
TH1, TH2   measured theta_{n-1}, theta_{n-2} [rad]
DR1, DR2   drive_{n-1}, drive_{n-2} [rad]
THP        real pendulum angle at the start of the previous step [rad]
BUF...     phi_{n-1} ... phi_{n-d}, the delay line [rad]
=========  ==========================================================

Parameter vector layout (`PAR_*` indices), length ``PAR_SIZE``: see
`LoopParameters.as_array` via `parameter_vector`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .params import LoopParameters

__all__ = [
    "ButcherTableau",
    "CASH_KARP",
    "STATE_PHI",
    "STATE_PHID",
    "STATE_TH",
    "STATE_THD",
    "STATE_TH1",
    "STATE_TH2",
    "STATE_DR1",
    "STATE_DR2",
    "STATE_THP",
    "STATE_SIZE",
    "PAR_SIZE",
    "second_difference",
    "pendulum_accel",
    "rk5_pendulum",
    "virtual_step",
    "real_step",
    "loop_step",
    "parameter_vector",
    "initial_state",
    "state_size",
    "LoopTrajectory",
    "simulate_loop",
    "loop_jacobian",
    "loop_jacobian_into",
]


@dataclass(frozen=True)
class ButcherTableau:
    """An explicit Runge-Kutta scheme as data.

    Attributes
    ----------
    name : str
    order : int
        Order of the propagated solution.
    a : tuple of tuple of float
        Lower-triangular stage coefficients, row i has i entries.
    b : tuple of float
        Weights of the propagated solution.
    c : tuple of float
        Nodes, c_i = sum_j a_ij.
    """

    name: str
    order: int
    a: tuple
    b: tuple
    c: tuple


# Cash and Karp, ACM Trans. Math. Softw. 16, 201 (1990): the "standard
# fifth-order Runge-Kutta routine" of Numerical Recipes (rkck), fifth-order
# solution.
CASH_KARP = ButcherTableau(
    name="cash-karp-5",
    order=5,
    a=(
        (),
        (1 / 5,),
        (3 / 40, 9 / 40),
        (3 / 10, -9 / 10, 6 / 5),
        (-11 / 54, 5 / 2, -70 / 27, 35 / 27),
        (1631 / 55296, 175 / 512, 575 / 13824, 44275 / 110592, 253 / 4096),
    ),
    b=(37 / 378, 0.0, 250 / 621, 125 / 594, 0.0, 512 / 1771),
    c=(0.0, 1 / 5, 3 / 10, 3 / 5, 1.0, 7 / 8),
)

# Coefficients as module constants, frozen into the compiled code.
_A = CASH_KARP.a
A21 = _A[1][0]
A31, A32 = _A[2]
A41, A42, A43 = _A[3]
A51, A52, A53, A54 = _A[4]
A61, A62, A63, A64, A65 = _A[5]
B1, B2, B3, B4, B5, B6 = CASH_KARP.b

STATE_PHI = 0
STATE_PHID = 1
STATE_TH = 2
STATE_THD = 3
STATE_TH1 = 4
STATE_TH2 = 5
STATE_DR1 = 6
STATE_DR2 = 7
STATE_THP = 8
STATE_SIZE = 9  # plus the delay line

PAR_DT = 0
PAR_BETA_V = 1
PAR_OMEGA_V2 = 2
PAR_AV = 3
PAR_BETA_R = 4
PAR_CQ_R = 5
PAR_CC_R = 6
PAR_OMEGA_R2 = 7
PAR_AR = 8
PAR_DELAY = 9
PAR_VELOCITY = 10
PAR_SIZE = 11

_jit = numba.njit(cache=True, fastmath=False, nogil=True)


@_jit
def second_difference(x_n, x_n1, x_n2, dt):
    """f'' of eq. (2): (x_n - 2 x_{n-1} + x_{n-2}) / dt^2 [rad/s^2]."""
    return (x_n - 2.0 * x_n1 + x_n2) / (dt * dt)


@_jit
def pendulum_accel(x, v, beta, cq, cc, omega2, forcing):
    """Angular acceleration of a horizontally driven damped pendulum.

    .. math:: \\ddot x = -2\\beta\\dot x - c_q \\dot x|\\dot x|
              - c_c\\,\\mathrm{sign}(\\dot x) - \\Omega^2 \\sin x - F \\cos x

    With ``forcing = a_v f''_v`` this is the virtual pendulum, eqs. (1)/(4);
    with ``forcing = -a_r f''_r`` the real one, eq. (3) (the lever arm
    reverses the sign). ``cq = cc = 0`` gives the paper's linear damping.

    Parameters
    ----------
    x : float
        Angle [rad].
    v : float
        Angular velocity [rad/s].
    beta : float
        Linear damping rate [1/s].
    cq : float
        Quadratic damping coefficient [1/rad].
    cc : float
        Coulomb friction [rad/s^2].
    omega2 : float
        Squared natural angular frequency [rad^2/s^2].
    forcing : float
        Coupling term a f'' [rad/s^2], held over the step.

    Returns
    -------
    float
        Angular acceleration [rad/s^2].
    """
    acc = -2.0 * beta * v - omega2 * math.sin(x) - forcing * math.cos(x)
    if cq != 0.0:
        acc -= cq * v * abs(v)
    if cc != 0.0:
        if v > 0.0:
            acc -= cc
        elif v < 0.0:
            acc += cc
    return acc


@_jit
def rk5_pendulum(x, v, h, beta, cq, cc, omega2, forcing):
    """Advance one pendulum by h with the Cash-Karp fifth-order step.

    Integrates y = (x, v), y' = (v, `pendulum_accel`) with the tableau
    `CASH_KARP` and the forcing held constant.

    Returns
    -------
    (float, float)
        Angle [rad] and angular velocity [rad/s] after the step.
    """
    k1x = v
    k1v = pendulum_accel(x, v, beta, cq, cc, omega2, forcing)
    x2 = x + h * (A21 * k1x)
    v2 = v + h * (A21 * k1v)
    k2x = v2
    k2v = pendulum_accel(x2, v2, beta, cq, cc, omega2, forcing)
    x3 = x + h * (A31 * k1x + A32 * k2x)
    v3 = v + h * (A31 * k1v + A32 * k2v)
    k3x = v3
    k3v = pendulum_accel(x3, v3, beta, cq, cc, omega2, forcing)
    x4 = x + h * (A41 * k1x + A42 * k2x + A43 * k3x)
    v4 = v + h * (A41 * k1v + A42 * k2v + A43 * k3v)
    k4x = v4
    k4v = pendulum_accel(x4, v4, beta, cq, cc, omega2, forcing)
    x5 = x + h * (A51 * k1x + A52 * k2x + A53 * k3x + A54 * k4x)
    v5 = v + h * (A51 * k1v + A52 * k2v + A53 * k3v + A54 * k4v)
    k5x = v5
    k5v = pendulum_accel(x5, v5, beta, cq, cc, omega2, forcing)
    x6 = x + h * (A61 * k1x + A62 * k2x + A63 * k3x + A64 * k4x + A65 * k5x)
    v6 = v + h * (A61 * k1v + A62 * k2v + A63 * k3v + A64 * k4v + A65 * k5v)
    k6x = v6
    k6v = pendulum_accel(x6, v6, beta, cq, cc, omega2, forcing)
    xn = x + h * (B1 * k1x + B3 * k3x + B4 * k4x + B6 * k6x)
    vn = v + h * (B1 * k1v + B3 * k3v + B4 * k4v + B6 * k6v)
    return xn, vn


@_jit
def virtual_step(x, p, theta_n):
    """Steps 1-4 of the loop: from a measured theta_n to drive_n.

    Parameters
    ----------
    x : ndarray, shape (STATE_SIZE + delay,)
        Loop state, updated in place (virtual pendulum, theta history,
        delay line).
    p : ndarray, shape (PAR_SIZE,)
        Parameter vector of `parameter_vector`.
    theta_n : float
        Angle of the real pendulum at step n [rad].

    Returns
    -------
    (float, float)
        drive_n [rad] (the actuator command f_{r,n}) and f''_{v,n} [rad/s^2]
        of eq. (2).
    """
    dt = p[PAR_DT]
    fv = second_difference(theta_n, x[STATE_TH1], x[STATE_TH2], dt)
    x[STATE_TH2] = x[STATE_TH1]
    x[STATE_TH1] = theta_n
    phi, phid = rk5_pendulum(
        x[STATE_PHI], x[STATE_PHID], dt, p[PAR_BETA_V], 0.0, 0.0, p[PAR_OMEGA_V2], p[PAR_AV] * fv
    )
    x[STATE_PHI] = phi
    x[STATE_PHID] = phid
    d = int(p[PAR_DELAY])
    if d == 0:
        drive = phi
    else:
        drive = x[STATE_SIZE + d - 1]
        for k in range(d - 1, 0, -1):
            x[STATE_SIZE + k] = x[STATE_SIZE + k - 1]
        x[STATE_SIZE] = phi
    return drive, fv


@_jit
def real_step(x, p, drive):
    """Step 5 of the loop: the simulated real pendulum, eq. (3), one dt on.

    Parameters
    ----------
    x : ndarray, shape (STATE_SIZE + delay,)
        Loop state, updated in place (real pendulum, drive history).
    p : ndarray, shape (PAR_SIZE,)
        Parameter vector; the real pendulum's entries may differ from the
        nominal ones the virtual pendulum is given.
    drive : float
        drive_n, the actuator command [rad].

    Returns
    -------
    float
        f''_{r,n} [rad/s^2], the second difference of the drive.
    """
    dt = p[PAR_DT]
    fr = second_difference(drive, x[STATE_DR1], x[STATE_DR2], dt)
    x[STATE_DR2] = x[STATE_DR1]
    x[STATE_DR1] = drive
    th = x[STATE_TH]
    thd = x[STATE_THD]
    if p[PAR_VELOCITY] != 0.0:
        thd = (th - x[STATE_THP]) / dt
    x[STATE_THP] = th
    th, thd = rk5_pendulum(
        th, thd, dt, p[PAR_BETA_R], p[PAR_CQ_R], p[PAR_CC_R], p[PAR_OMEGA_R2], -p[PAR_AR] * fr
    )
    x[STATE_TH] = th
    x[STATE_THD] = thd
    return fr


@_jit
def loop_step(x, p):
    """One whole loop step in simulation: `virtual_step` then `real_step`.

    Parameters
    ----------
    x : ndarray, shape (STATE_SIZE + delay,)
        Loop state, updated in place; on entry x[STATE_TH] is theta_n.
    p : ndarray, shape (PAR_SIZE,)

    Returns
    -------
    (float, float, float, float)
        theta_n [rad], drive_n [rad], f''_v,n and f''_r,n [rad/s^2].
    """
    theta_n = x[STATE_TH]
    drive, fv = virtual_step(x, p, theta_n)
    fr = real_step(x, p, drive)
    return theta_n, drive, fv, fr


def parameter_vector(
    params: LoopParameters,
    *,
    true_f_r_hz: float | None = None,
    linear: bool = False,
) -> np.ndarray:
    """Pack `LoopParameters` into the float64 vector the compiled step reads.

    Parameters
    ----------
    params : LoopParameters
        Must have dt_s > 0.
    true_f_r_hz : float, optional
        Natural frequency of the simulated real pendulum [Hz] when it differs
        from the nominal f_r that sets the virtual pendulum (omega_v =
        wbar 2 pi f_r). Default: the nominal one.
    linear : bool
        Drop the quadratic and Coulomb damping terms (for linearisation).

    Returns
    -------
    ndarray, shape (PAR_SIZE,)
    """
    if params.dt_s <= 0:
        raise ValueError(f"dt: expected a number > 0 for the loop step, found {params.dt_s!r}")
    w0 = params.omega0
    wr = 2.0 * math.pi * (params.f_r_hz if true_f_r_hz is None else true_f_r_hz)
    dm = params.damping_r
    p = np.zeros(PAR_SIZE)
    p[PAR_DT] = params.dt_s
    p[PAR_BETA_V] = params.beta_v_per_s
    p[PAR_OMEGA_V2] = (params.wbar * w0) ** 2
    p[PAR_AV] = params.a_v
    p[PAR_BETA_R] = dm.beta_per_s
    p[PAR_CQ_R] = 0.0 if linear else dm.quadratic_per_rad
    p[PAR_CC_R] = 0.0 if linear else dm.coulomb_rad_per_s2
    p[PAR_OMEGA_R2] = wr * wr
    p[PAR_AR] = params.a_r
    p[PAR_DELAY] = params.delay_steps
    p[PAR_VELOCITY] = 1.0 if params.velocity == "difference" else 0.0
    return p


def state_size(delay_steps: int) -> int:
    """Length of the loop state for a given output delay [steps]."""
    return STATE_SIZE + int(delay_steps)


def initial_state(phi0_rad: float, delay_steps: int = 0, theta0_rad: float = 0.0) -> np.ndarray:
    """The loop state before step 0: both pendula at rest.

    phi_{-1} = phi_{-2} = phi_0 (virtual pendulum at rest at phi_0), theta_0 =
    theta_{-1} = theta_{-2} = theta0 (default 0, the paper's start), the
    delay line full of phi_0.

    Returns
    -------
    ndarray, shape (STATE_SIZE + delay_steps,)
    """
    x = np.zeros(state_size(delay_steps))
    x[STATE_PHI] = phi0_rad
    x[STATE_TH] = theta0_rad
    x[STATE_TH1] = theta0_rad
    x[STATE_TH2] = theta0_rad
    x[STATE_THP] = theta0_rad
    x[STATE_DR1] = phi0_rad
    x[STATE_DR2] = phi0_rad
    x[STATE_SIZE:] = phi0_rad
    return x


@dataclass(frozen=True)
class LoopTrajectory:
    """Time histories of a simulated loop run.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Sample times n dt [s].
    theta_rad, phi_rad : ndarray, shape (n,)
        theta_n (real) and phi_n (virtual) [rad].
    drive_rad : ndarray, shape (n,)
        drive_n [rad].
    fv, fr : ndarray, shape (n,)
        f''_v,n and f''_r,n [rad/s^2].
    final_state : ndarray, shape (STATE_SIZE + delay,)
        Loop state after the last step.
    """

    t_s: np.ndarray
    theta_rad: np.ndarray
    phi_rad: np.ndarray
    drive_rad: np.ndarray
    fv: np.ndarray
    fr: np.ndarray
    final_state: np.ndarray


@_jit
def _run(x, p, n, out):
    for i in range(n):
        th, dr, fv, fr = loop_step(x, p)
        out[i, 0] = th
        out[i, 1] = x[STATE_PHI]
        out[i, 2] = dr
        out[i, 3] = fv
        out[i, 4] = fr


def simulate_loop(
    params: LoopParameters,
    n_steps: int,
    phi0_rad: float = 0.3,
    *,
    state: np.ndarray | None = None,
    true_f_r_hz: float | None = None,
) -> LoopTrajectory:
    """Run the loop step ``n_steps`` times on the simulated real pendulum.

    Parameters
    ----------
    params : LoopParameters
    n_steps : int
        Number of loop steps (round(duration / dt) on the command line).
    phi0_rad : float
        Initial virtual angle [rad], ignored when ``state`` is given.
    state : ndarray, optional
        Loop state to start from (copied, not mutated).
    true_f_r_hz : float, optional
        See `parameter_vector`.

    Returns
    -------
    LoopTrajectory
    """
    n = int(n_steps)
    if n < 0:
        raise ValueError(f"n_steps: expected a whole number >= 0, found {n_steps!r}")
    p = parameter_vector(params, true_f_r_hz=true_f_r_hz)
    if state is None:
        x = initial_state(phi0_rad, params.delay_steps)
    else:
        x = np.array(state, dtype=float, copy=True)
        if x.shape != (state_size(params.delay_steps),):
            raise ValueError(
                f"state: expected shape ({state_size(params.delay_steps)},), found {x.shape}"
            )
    out = np.empty((n, 5))
    _run(x, p, n, out)
    return LoopTrajectory(
        t_s=np.arange(n) * params.dt_s,
        theta_rad=out[:, 0],
        phi_rad=out[:, 1],
        drive_rad=out[:, 2],
        fv=out[:, 3],
        fr=out[:, 4],
        final_state=x,
    )


@_jit
def loop_jacobian_into(p, h, m):
    """Exact linearisation of `loop_step` about the rest state, written into ``m``.

    Central differences of the very step code: the map is odd about x = 0
    (sin odd, cos even, everything else linear), so the O(h^2) truncation is
    of relative size h^2 / 6 (~1e-15 for h = 1e-7) and no second copy of
    the step exists.

    Parameters
    ----------
    p : ndarray, shape (PAR_SIZE,)
        Parameter vector (linear damping only: the Coulomb term has no
        linearisation at rest).
    h : float
        Perturbation [rad or rad/s].
    m : ndarray, shape (n_state, n_state)
        Output: M with x_{n+1} = M x_n to first order, n_state = STATE_SIZE + delay.
    """
    n_state = m.shape[0]
    xp = np.empty(n_state)
    xm = np.empty(n_state)
    for j in range(n_state):
        for i in range(n_state):
            xp[i] = 0.0
            xm[i] = 0.0
        xp[j] = h
        xm[j] = -h
        loop_step(xp, p)
        loop_step(xm, p)
        for i in range(n_state):
            m[i, j] = (xp[i] - xm[i]) / (2.0 * h)


def loop_jacobian(p, n_state, h=1e-7):
    """M = d(loop_step)/dx at rest; see `loop_jacobian_into`.

    Returns
    -------
    ndarray, shape (n_state, n_state)
    """
    m = np.empty((int(n_state), int(n_state)))
    loop_jacobian_into(p, float(h), m)
    return m
