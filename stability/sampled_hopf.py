"""The Neimark-Sacker coefficient of the sampled loop: l1 of the rig's very loop step.

The loop map G (one `stability.step.loop_step`, the code the rig runs and the
sampled tongue linearises) is odd as well. At the edge, M q = mu q with
|mu| = 1, mu = exp(i theta_0); M^T p = conj(mu) p, <p, q> = 1; the map's
third-order form C(q, q, conj q) comes from careful finite differences of the
step itself (polarisation of C(x, x, x) = 6 x the cubic part of G along x,
whose cubic part is separated from the linear and quintic ones by a
Richardson combination of central differences at three step sizes). The
Neimark-Sacker coefficient (Kuznetsov, eq. (4.22), B = 0) is
d = Re(exp(-i theta_0) <p, C(q, q, conj q)>) / 2, and the equivalent
continuous-time coefficient l1 = d / theta_0 (over one step of dt the flow's
normal form gives d = omega dt l1), which tends to the continuous l1 as
dt -> 0 (tested). The amplitude coefficient uses the same formula with
sigma = log(rho) / dt.
"""

from __future__ import annotations

import numba
import numpy as np

from .criticality import HopfCoefficients, _amp
from .model import ModelParameters
from .paper import PAPER, check_positive
from .step import (
    PAR_AR,
    PAR_AV,
    PAR_OMEGA_V2,
    STATE_TH,
    W_ROWS,
    checked_state_size,
    loop_jacobian_into,
    loop_lanes,
    parameter_vector,
)

__all__ = ["sampled_hopf_coefficients"]


@numba.njit(cache=True, nogil=True)
def _map_many(xs, ps):
    # xs (n_state, L), ps (PAR_SIZE, L): a point per column, as loop_lanes takes them
    w = np.empty((W_ROWS, xs.shape[1]))
    loop_lanes(xs, ps, w)


@numba.njit(cache=True, nogil=True)
def _jacobians(ps, h, out):
    for i in range(ps.shape[0]):
        loop_jacobian_into(ps[i], h, out[i])


def _map(xs: np.ndarray, ps: np.ndarray) -> np.ndarray:
    """One loop step of each row of ``xs`` with the parameters of ``ps`` (copies)."""
    y = np.ascontiguousarray(np.asarray(xs, dtype=float).T)
    _map_many(y, np.ascontiguousarray(np.asarray(ps, dtype=float).T))
    return np.ascontiguousarray(y.T)


_STEPS = (1.0, 2.0, 3.0)


def _cubic_part(dirs: np.ndarray, ps: np.ndarray, h: np.ndarray) -> np.ndarray:
    """6 x the cubic part of the loop map along each real direction, C(x, x, x).

    D(s) = (G(s x) - G(-s x)) / 2 = s A x + s^3 T / 6 + s^5 E + O(s^7) at
    s = h, 2h, 3h; the Richardson combination that keeps s^3 and removes s
    and s^5 gives T to O(h^4) relative.
    """
    n = dirs.shape[0]
    rows = []
    for s in _STEPS:
        rows.append(dirs * (s * h)[:, None])
    x = np.concatenate([np.concatenate(rows), -np.concatenate(rows)])
    pp = np.concatenate([ps] * (2 * len(_STEPS)))
    y = _map(x, pp)
    half = len(_STEPS) * n
    d = 0.5 * (y[:half] - y[half:])
    d = d.reshape(len(_STEPS), n, -1)
    # solve [s, s^3, s^5] c = D for the s^3 coefficient, s in h*(1, 2, 3)
    v = np.array([[s, s**3, s**5] for s in _STEPS])
    coef = np.linalg.inv(v)[1]  # row giving the s^3 coefficient (in units of h)
    c3 = np.tensordot(coef, d, axes=(0, 0)) / (h**3)[:, None]
    return 6.0 * c3


def _c_qqqbar(q: np.ndarray, ps: np.ndarray, h: np.ndarray) -> np.ndarray:
    """C(q, q, conj q) of the loop map from four cubic evaluations (polarisation).

    With q = u + i v and T(x) = C(x, x, x):
    C(q, q, conj q) = T(u) + C(u, v, v) + i (C(u, u, v) + T(v)),
    C(u, u, v) = (T(u + v) - T(u - v) - 2 T(v)) / 6,
    C(u, v, v) = (T(u + v) + T(u - v) - 2 T(u)) / 6.
    """
    u, v = q.real, q.imag
    n = q.shape[0]
    t = _cubic_part(
        np.concatenate([u, v, u + v, u - v]), np.concatenate([ps] * 4), np.concatenate([h] * 4)
    )
    tu, tv, tp, tm = t[:n], t[n : 2 * n], t[2 * n : 3 * n], t[3 * n :]
    cuuv = (tp - tm - 2.0 * tv) / 6.0
    cuvv = (tp + tm - 2.0 * tu) / 6.0
    return tu + cuvv + 1j * (cuuv + tv)


def sampled_hopf_coefficients(
    wbar,
    a_v,
    a_r,
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    dt=PAPER.dt_s,
    *,
    delay_steps=0,
    velocity="state",
    beta_r=None,
    h_rad=0.02,
) -> HopfCoefficients:
    """Neimark-Sacker coefficient of the loop map at sampled boundary points.

    Parameters
    ----------
    wbar, a_v, a_r : array_like, shape (n,)
        Points on the sampled boundary (rho(M) = 1 there).
    beta, f_r, dt : float
        [1/s], [Hz], loop period [s] > 0.
    delay_steps : int
        Output delay [steps].
    velocity : {"state", "difference"}
    beta_r : float, optional
        Real pendulum's linear damping [1/s].
    h_rad : float
        Base step of the finite differences, in theta [rad] along q.

    Returns
    -------
    HopfCoefficients
        ``l1`` is the equivalent continuous-time coefficient d / theta_0
        (module docstring), ``omega_rad_s`` = theta_0 / dt.
    """
    check_positive("dt", dt)
    w, av, ar = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (wbar, a_v, a_r))
    w, av, ar = np.broadcast_arrays(w, av, ar)
    n = w.size
    model = ModelParameters.from_rates(beta, f_r, dt, delay_steps, velocity, beta_r)
    p0 = parameter_vector(model.at(), linear=True)
    ns = checked_state_size(delay_steps, lanes=2 * n, jacobian=True)  # m and its transpose's eig
    ps = np.tile(p0, (n, 1))
    ps[:, PAR_OMEGA_V2] = p0[PAR_OMEGA_V2] * w * w
    ps[:, PAR_AV] = av
    ps[:, PAR_AR] = ar
    m = np.empty((n, ns, ns))
    _jacobians(ps, 1e-7, m)
    lam, vr = np.linalg.eig(m)
    score = np.where(lam.imag > 0, np.abs(lam), -np.inf)
    k = np.argmax(score, axis=1)
    idx = np.arange(n)
    mu = lam[idx, k]
    q = vr[idx, :, k]
    q = q / q[:, STATE_TH : STATE_TH + 1]
    lt, vl = np.linalg.eig(np.transpose(m, (0, 2, 1)))
    kl = np.argmin(np.abs(lt - np.conj(mu)[:, None]), axis=1)
    p = vl[idx, :, kl]
    p = p / np.conj(np.einsum("ni,ni->n", np.conj(p), q))[:, None]
    # step so that the theta component of s q is h_rad at s = h
    h = np.full(n, h_rad)
    cq = _c_qqqbar(q, ps, h)
    theta0 = np.angle(mu)
    g21 = np.einsum("ni,ni->n", np.conj(p), cq)
    dcoef = 0.5 * np.real(np.exp(-1j * theta0) * g21)
    l1 = dcoef / theta0
    omega = theta0 / dt
    # d sigma / d wbar, sigma = log rho / dt, by central differences of the multiplier
    hw = 1e-5
    dsig = np.empty(n)
    rr = []
    for sgn in (1.0, -1.0):
        pq = ps.copy()
        pq[:, PAR_OMEGA_V2] = p0[PAR_OMEGA_V2] * (w + sgn * hw) ** 2
        mm = np.empty((n, ns, ns))
        _jacobians(pq, 1e-7, mm)
        rr.append(np.max(np.abs(np.linalg.eigvals(mm)), axis=1))
    dsig = (np.log(rr[0]) - np.log(rr[1])) / (2 * hw) / dt
    return HopfCoefficients(w, av, ar, omega, l1, dsig, _amp(dsig, omega, l1), float(dt))
