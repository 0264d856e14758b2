"""Criticality of the Hopf bifurcation on the tongue's boundary.

On the boundary of the tongue a pair of eigenvalues of the rest state
crosses the imaginary axis (continuous theory) or a pair of multipliers of
the loop map crosses the unit circle (sampled loop, a Neimark-Sacker
bifurcation). The linear theory says where; the cubic terms of eqs. (3) and
(4) say how: the first Lyapunov coefficient l1 decides whether the
oscillation is born small and grows continuously with the distance from the
edge (l1 < 0, supercritical, a soft onset, no hysteresis), or jumps to a
finite amplitude with a range of coexistence and hysteresis (l1 > 0,
subcritical, a hard onset). The linear tongue depends on abar = sqrt(a_v a_r)
only; the cubic terms depend on a_v and a_r apart.

Continuous model
----------------
Eqs. (3) and (4) with f_v = theta, f_r = phi and the accelerations solved
explicitly (`stability.equations.nonlinear_rhs`),

.. math::
    \\ddot\\theta = \\frac{F_r + a_r\\cos\\theta\\,F_v}{1 + a_r a_v\\cos\\theta\\cos\\phi},\\quad
    \\ddot\\phi = \\frac{F_v - a_v\\cos\\phi\\,F_r}{1 + a_r a_v\\cos\\theta\\cos\\phi},

F_r = -2 beta_r theta' - omega_0^2 sin theta, F_v = -2 beta_v phi' -
wbar^2 omega_0^2 sin phi, state x = (theta, theta', phi, phi'). sympy gives
the Jacobian A, its derivative in wbar and the third-derivative tensor C at
rest (`derive_cubic`, carried as generated code in ``_cubic_forms.py``); the
second-derivative form B vanishes because the
system is odd (x -> -x). With A q = i omega q, A^T p = -i omega p,
<p, q> = conj(p) . q = 1, Kuznetsov's formula (Elements of Applied
Bifurcation Theory, 3rd ed., Springer 2004, eq. (3.20)) reduces to

.. math:: l_1 = \\frac{1}{2\\omega}\\,\\mathrm{Re}\\,\\langle p, C(q, q, \\bar q)\\rangle .

Normalisation: q is scaled so that its theta component is 1, so that
theta = 2 Re z on the centre manifold and l1 is in 1/rad^2 (the sign does not
depend on the normalisation, the value does). Near the edge the normal form
z' = (sigma + i omega) z + omega l1 z |z|^2 gives a periodic orbit of
theta-amplitude

.. math:: X = 2\\sqrt{\\sigma / (\\omega |l_1|)} = k\\sqrt{\\delta},\\qquad
          k = 2\\sqrt{\\sigma' / (\\omega |l_1|)},

with sigma = sigma' delta the growth rate of the rest state a distance delta
(in wbar) inside the edge: a stable orbit inside the tongue when l1 < 0, an
unstable one outside when l1 > 0 (the threshold of the hard onset).

Sampled loop
------------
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

import functools
import math
from dataclasses import dataclass, field

import numba
import numpy as np

from .params import PAPER, CouplingSplit, check_nonnegative, check_positive
from .step import (
    PAR_AR,
    PAR_AV,
    PAR_OMEGA_V2,
    STATE_TH,
    W_ROWS,
    loop_jacobian_into,
    loop_lanes,
    parameter_vector,
    state_size,
)
from .tongue import TongueBoundary, critical_wbar

__all__ = [
    "HopfCoefficients",
    "BautinPoint",
    "CriticalityResult",
    "derive_cubic",
    "generate_cubic_source",
    "hopf_coefficients",
    "sampled_hopf_coefficients",
    "tongue_criticality",
    "tongue_bautin",
    "bautin_points",
    "PeriodicOrbit",
    "periodic_orbit",
]

EDGES = ("low", "high")


# ----------------------------------------------------------------------------
# the symbolic cubic terms of eqs. (3), (4)


@functools.lru_cache(maxsize=1)
def derive_cubic():
    """Jacobian, its wbar-derivative and third-derivative tensor of eqs. (3)/(4) at rest.

    Returns
    -------
    dict
        ``"rhs"``: the sympy right-hand side (4 expressions in theta, theta',
        phi, phi'); ``"A"``, ``"dA_dwbar"``, ``"C"``: compiled functions of
        (wbar, a_v, a_r, beta_v, beta_r, omega_0) returning nested lists:
        A [4][4], dA/dwbar [4][4] and the symmetric tensor
        C[i][j][k][l] = d^3 F_i / dx_j dx_k dx_l at x = 0; ``"B_zero"``:
        True when every second derivative at rest vanishes (checked here).

    Notes
    -----
    Cached: the derivation runs once per process (about a second).
    """
    import sympy as sp

    th, thd, ph, phd = sp.symbols("theta thetadot phi phidot", real=True)
    wbar, a_v, a_r, bv, br, w0 = sp.symbols("wbar a_v a_r beta_v beta_r omega_0", real=True)
    x = (th, thd, ph, phd)
    fr = -2 * br * thd - w0**2 * sp.sin(th)
    fv = -2 * bv * phd - wbar**2 * w0**2 * sp.sin(ph)
    det = 1 + a_r * a_v * sp.cos(th) * sp.cos(ph)
    thdd = (fr + a_r * sp.cos(th) * fv) / det
    phdd = (fv - a_v * sp.cos(ph) * fr) / det
    rhs = (thd, thdd, phd, phdd)
    zero = dict.fromkeys(x, 0)
    args = (wbar, a_v, a_r, bv, br, w0)
    jac = [[sp.simplify(sp.diff(f, xj).subs(zero)) for xj in x] for f in rhs]
    djac = [[sp.diff(e, wbar) for e in row] for row in jac]
    b_zero = all(
        sp.simplify(sp.diff(f, xj, xk).subs(zero)) == 0
        for f in (thdd, phdd)
        for j, xj in enumerate(x)
        for xk in x[j:]
    )
    cten = [[[[sp.Integer(0)] * 4 for _ in range(4)] for _ in range(4)] for _ in range(4)]
    for i, f in enumerate(rhs):
        if i in (0, 2):
            continue
        for j in range(4):
            dj = sp.diff(f, x[j])
            for k in range(j, 4):
                dk = sp.diff(dj, x[k])
                for m in range(k, 4):
                    v = sp.simplify(sp.diff(dk, x[m]).subs(zero))
                    for a, b, c in {
                        (j, k, m),
                        (j, m, k),
                        (k, j, m),
                        (k, m, j),
                        (m, j, k),
                        (m, k, j),
                    }:
                        cten[i][a][b][c] = v
    return {
        "rhs": rhs,
        "symbols": {"state": x, "params": args},
        "expressions": {"A": jac, "dA_dwbar": djac, "C": cten},
        "A": sp.lambdify(args, jac, "numpy"),
        "dA_dwbar": sp.lambdify(args, djac, "numpy"),
        "C": sp.lambdify(args, cten, "numpy"),
        "B_zero": bool(b_zero),
    }


_GENERATED = "_cubic_forms.py"


def generate_cubic_source() -> str:
    """Python source of `derive_cubic`'s A, dA/dwbar and C (the module _cubic_forms.py).

    The derivation takes about a second and needs sympy; the package carries its
    result as generated code so that `tongue --criticality` starts at once. A test
    regenerates this text and compares it with the file, so the two cannot drift.

    Returns
    -------
    str
    """
    import sympy as sp

    d = derive_cubic()
    names = ", ".join(str(v) for v in d["symbols"]["params"])

    def nested(e, indent):
        if isinstance(e, list):
            inner = ",\n".join(" " * (indent + 4) + nested(v, indent + 4).lstrip() for v in e)
            return "[\n" + inner + ",\n" + " " * indent + "]"
        return sp.pycode(sp.sympify(e))

    out = [
        '"""Generated by stability.criticality.generate_cubic_source(): do not edit.',
        "",
        "The Jacobian at rest, its derivative in wbar and the third-derivative tensor of",
        "eqs. (3)/(4) with the accelerations solved (state theta, theta', phi, phi').",
        '"""',
        "",
        "# ruff: noqa: E501",
        "",
        f"B_ZERO = {d['B_zero']!r}",
        "",
    ]
    for fname, key in (
        ("jacobian", "A"),
        ("jacobian_dwbar", "dA_dwbar"),
        ("third_derivatives", "C"),
    ):
        out += [
            "",
            f"def {fname}({names}):",
            f"    return {nested(d['expressions'][key], 4)}",
            "",
        ]
    return "\n".join(out)


@functools.lru_cache(maxsize=1)
def _forms():
    from . import _cubic_forms as g

    return {"A": g.jacobian, "dA_dwbar": g.jacobian_dwbar, "C": g.third_derivatives}


def _stack(nested, shape, n):
    """Nested lists of scalars/arrays (lambdify output) -> array of shape (n, *shape)."""
    arr = np.empty((n, *shape))
    for idx in np.ndindex(*shape):
        v = nested
        for i in idx:
            v = v[i]
        arr[(slice(None), *idx)] = np.broadcast_to(np.asarray(v, dtype=float), (n,))
    return arr


@dataclass(frozen=True)
class HopfCoefficients:
    """First Lyapunov coefficients at points of the boundary.

    Attributes
    ----------
    wbar, a_v, a_r : ndarray, shape (n,)
        The boundary points and couplings.
    omega_rad_s : ndarray, shape (n,)
        Frequency of the critical pair [rad/s] (continuous), or
        theta_0 / dt (sampled).
    l1 : ndarray, shape (n,)
        First Lyapunov coefficient [1/rad^2], q normalised to a theta
        component of 1 (module docstring). < 0: supercritical (soft onset).
    dsigma_dwbar : ndarray, shape (n,)
        d(growth rate of the rest state)/d wbar at the edge [1/s].
    amp : ndarray, shape (n,)
        k of X = k sqrt(delta) [rad per sqrt(wbar)], delta the distance from
        the edge on the side where the orbit exists.
    dt : float
        0 for the continuous theory.
    """

    wbar: np.ndarray
    a_v: np.ndarray
    a_r: np.ndarray
    omega_rad_s: np.ndarray
    l1: np.ndarray
    dsigma_dwbar: np.ndarray
    amp: np.ndarray
    dt: float = 0.0


def _amp(dsig, omega, l1):
    with np.errstate(divide="ignore", invalid="ignore"):
        return 2.0 * np.sqrt(np.abs(dsig) / (omega * np.abs(l1)))


def hopf_coefficients(
    wbar, a_v, a_r, beta=PAPER.beta_per_s, f_r=PAPER.f_r_hz, *, beta_r=None, cubic=None
) -> HopfCoefficients:
    """l1 of the continuous model at boundary points (vectorised).

    Parameters
    ----------
    wbar, a_v, a_r : array_like, shape (n,)
        Points on the boundary of the continuous tongue (the rest state
        has a pair of eigenvalues on the imaginary axis there).
    beta, f_r : float
        Damping of the virtual pendulum (and the real one unless ``beta_r``)
        [1/s]; natural frequency of the real pendulum [Hz].
    beta_r : float, optional
        Linear damping of the real pendulum [1/s].
    cubic : callable, optional
        ``f(wbar, a_v, a_r, beta_v, beta_r, omega_0) -> C`` (nested, as
        `derive_cubic`'s ``"C"``) to use instead of the symbolic tensor: the
        tests pass finite-difference forms here.

    Returns
    -------
    HopfCoefficients
        Kuznetsov's formula, eq. (3.20) with B = 0 (module docstring).
    """
    d = _forms()
    w, av, ar = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (wbar, a_v, a_r))
    w, av, ar = np.broadcast_arrays(w, av, ar)
    n = w.size
    bv = check_nonnegative("beta", beta)
    br = bv if beta_r is None else check_nonnegative("beta_r", beta_r)
    w0 = 2.0 * math.pi * check_positive("fr", f_r)
    args = (w, av, ar, bv, br, w0)
    a = _stack(d["A"](*args), (4, 4), n)
    da = _stack(d["dA_dwbar"](*args), (4, 4), n)
    c = _stack((cubic or d["C"])(*args), (4, 4, 4, 4), n)
    lam, vr = np.linalg.eig(a)
    # the critical pair: the eigenvalue of largest real part with Im > 0
    score = np.where(lam.imag > 0, lam.real, -np.inf)
    k = np.argmax(score, axis=1)
    idx = np.arange(n)
    mu = lam[idx, k]
    q = vr[idx, :, k]
    q = q / q[:, 0:1]
    lt, vl = np.linalg.eig(np.transpose(a, (0, 2, 1)))
    kl = np.argmin(np.abs(lt - np.conj(mu)[:, None]), axis=1)
    p = vl[idx, :, kl]
    p = p / np.conj(np.einsum("ni,ni->n", np.conj(p), q))[:, None]
    cqqq = np.einsum("nijkl,nj,nk,nl->ni", c, q, q, np.conj(q))
    omega = mu.imag
    l1 = np.real(np.einsum("ni,ni->n", np.conj(p), cqqq)) / (2.0 * omega)
    dlam = np.einsum("ni,nij,nj->n", np.conj(p), da, q)
    dsig = dlam.real
    return HopfCoefficients(w, av, ar, omega, l1, dsig, _amp(dsig, omega, l1), 0.0)


# ----------------------------------------------------------------------------
# the sampled loop: derivatives of the loop map to third order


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
    from .params import DampingModel, LoopParameters

    check_positive("dt", dt)
    w, av, ar = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (wbar, a_v, a_r))
    w, av, ar = np.broadcast_arrays(w, av, ar)
    n = w.size
    bv = check_nonnegative("beta", beta)
    br = bv if beta_r is None else check_nonnegative("beta_r", beta_r)
    base = LoopParameters(
        wbar=1.0,
        a_v=0.0,
        a_r=0.0,
        beta_v_per_s=bv,
        f_r_hz=f_r,
        dt_s=dt,
        damping_r=DampingModel(br),
        delay_steps=delay_steps,
        velocity=velocity,
    )
    p0 = parameter_vector(base, linear=True)
    ns = state_size(delay_steps)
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


# ----------------------------------------------------------------------------
# along the tongue


@dataclass(frozen=True)
class BautinPoint:
    """A generalised Hopf point: l1 changes sign along an edge.

    Attributes
    ----------
    edge : {"low", "high"}
    abar, wbar : float
    """

    edge: str
    abar: float
    wbar: float

    def to_dict(self) -> dict:
        """{"edge", "abar", "wbar"}."""
        return {"edge": self.edge, "abar": float(self.abar), "wbar": float(self.wbar)}


@dataclass(frozen=True)
class CriticalityResult:
    """l1 along both edges of a tongue.

    Attributes
    ----------
    boundary : TongueBoundary
        The edges (continuous, or sampled when ``dt`` > 0).
    split : CouplingSplit
    a_v, a_r : ndarray, shape (m,)
        Couplings of each row.
    low, high : HopfCoefficients
        At the lower and upper edges (NaN where there is no edge).
    bautin : list of BautinPoint
        Sign changes of l1 along each edge over the tongue's own range, from
        its tip to abar = `ABAR_MAX` (`tongue_bautin`), whatever rows were
        asked; refined in abar to 1e-6.
    """

    boundary: TongueBoundary
    split: CouplingSplit
    a_v: np.ndarray
    a_r: np.ndarray
    low: HopfCoefficients
    high: HopfCoefficients
    bautin: list = field(default_factory=list)

    def rows(self) -> list[dict]:
        """Per abar: a_v, a_r, l1_low, l1_high, amp_low, amp_high (None where no edge)."""
        out = []
        for i in range(self.boundary.abar.size):

            def num(x):
                return float(x) if np.isfinite(x) else None

            out.append(
                {
                    "a_v": float(self.a_v[i]),
                    "a_r": float(self.a_r[i]),
                    "l1_low": num(self.low.l1[i]),
                    "l1_high": num(self.high.l1[i]),
                    "amp_low": num(self.low.amp[i]),
                    "amp_high": num(self.high.amp[i]),
                }
            )
        return out


def _coefficients(wb, av, ar, beta, f_r, dt, delay_steps, velocity, beta_r):
    """HopfCoefficients at finite points, NaN elsewhere."""
    ok = np.isfinite(wb)
    n = wb.size
    nan = np.full(n, np.nan)
    res = [nan.copy() for _ in range(4)]
    if ok.any():
        if dt > 0:
            c = sampled_hopf_coefficients(
                wb[ok],
                av[ok],
                ar[ok],
                beta,
                f_r,
                dt,
                delay_steps=delay_steps,
                velocity=velocity,
                beta_r=beta_r,
            )
        else:
            c = hopf_coefficients(wb[ok], av[ok], ar[ok], beta, f_r, beta_r=beta_r)
        for r, v in zip(res, (c.omega_rad_s, c.l1, c.dsigma_dwbar, c.amp), strict=True):
            r[ok] = v
    return HopfCoefficients(wb, av, ar, *res, dt=float(dt))


def _edges(abar, beta, f_r, dt, delay_steps, velocity, beta_r, wbar_min, wbar_max):
    if dt > 0:
        from .sampled import sampled_boundaries

        return sampled_boundaries(
            abar,
            beta,
            f_r,
            dt,
            delay_steps=delay_steps,
            velocity=velocity,
            beta_r=beta_r,
            wbar_min=wbar_min,
            wbar_max=wbar_max,
        )
    return critical_wbar(abar, beta, f_r, beta_r=beta_r, wbar_min=wbar_min, wbar_max=wbar_max)


def tongue_criticality(
    abar,
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    dt=0.0,
    *,
    split: CouplingSplit | None = None,
    delay_steps=0,
    velocity="state",
    beta_r=None,
    wbar_min=0.3,
    wbar_max=3.0,
    boundary: TongueBoundary | None = None,
    bautin_tol=1e-6,
    bautin_over="tongue",
) -> CriticalityResult:
    """First Lyapunov coefficient along both edges of the tongue.

    Parameters
    ----------
    abar : array_like, shape (m,)
        Rows of the tongue.
    beta, f_r : float
        [1/s], [Hz].
    dt : float
        0: continuous model, eqs. (3)/(4); > 0: the sampled loop map.
    split : CouplingSplit, optional
        Default a_v = a_r = abar.
    delay_steps, velocity, beta_r
        As in `stability.sampled.sampled_boundaries`.
    wbar_min, wbar_max : float
        Range of the edges.
    boundary : TongueBoundary, optional
        Edges already computed for these rows (the same dt).
    bautin_tol : float
        Tolerance in abar of the Bautin points.
    bautin_over : {"tongue", "rows"}
        Search the Bautin points over the tongue's own range (`tongue_bautin`:
        from its tip to `ABAR_MAX`, whatever rows were asked; the default) or
        only between the rows asked.

    Returns
    -------
    CriticalityResult
    """
    split = split or CouplingSplit()
    a = np.atleast_1d(np.asarray(abar, dtype=float))
    dt = check_nonnegative("dt", dt)
    if boundary is None:
        boundary = _edges(a, beta, f_r, dt, delay_steps, velocity, beta_r, wbar_min, wbar_max)
    av, ar = split.couplings(a)
    kw = (beta, f_r, dt, delay_steps, velocity, beta_r)
    low = _coefficients(boundary.wbar_low, av, ar, *kw)
    high = _coefficients(boundary.wbar_high, av, ar, *kw)
    if bautin_over not in ("tongue", "rows"):
        raise ValueError(f"bautin_over: expected 'tongue' or 'rows', found {bautin_over!r}")
    if bautin_over == "tongue":
        bautin = tongue_bautin(
            beta,
            f_r,
            dt,
            split=split,
            delay_steps=delay_steps,
            velocity=velocity,
            beta_r=beta_r,
            tol=bautin_tol,
        )
        return CriticalityResult(boundary, split, av, ar, low, high, bautin)
    bautin = []
    for edge, coef in (("low", low), ("high", high)):
        l1 = coef.l1
        for i in range(a.size - 1):
            if np.isfinite(l1[i]) and np.isfinite(l1[i + 1]) and l1[i] * l1[i + 1] < 0:
                bautin.append(
                    _refine_bautin(
                        edge, a[i], a[i + 1], l1[i], split, kw, wbar_min, wbar_max, bautin_tol
                    )
                )
    return CriticalityResult(boundary, split, av, ar, low, high, bautin)


def _l1_at(edge, abar, split, kw, wbar_min, wbar_max):
    beta, f_r, dt, delay_steps, velocity, beta_r = kw
    b = _edges(np.array([abar]), beta, f_r, dt, delay_steps, velocity, beta_r, wbar_min, wbar_max)
    wb = b.wbar_low if edge == "low" else b.wbar_high
    av, ar = split.couplings(np.array([abar]))
    c = _coefficients(wb, av, ar, *kw)
    return float(c.l1[0]), float(wb[0])


def _refine_bautin(edge, a0, a1, l0, split, kw, wmin, wmax, tol):
    s0 = math.copysign(1.0, l0)
    w = math.nan
    for _ in range(60):
        if a1 - a0 <= tol:
            break
        mid = 0.5 * (a0 + a1)
        lm, w = _l1_at(edge, mid, split, kw, wmin, wmax)
        if not math.isfinite(lm):
            break
        if math.copysign(1.0, lm) == s0:
            a0 = mid
        else:
            a1 = mid
    abar = 0.5 * (a0 + a1)
    _, w = _l1_at(edge, abar, split, kw, wmin, wmax)
    return BautinPoint(edge, abar, w)


#: Top of the tongue's own range in abar: a_v a_r = abar^2 < 1 keeps the mass
#: matrix of eqs. (3), (4) invertible (its determinant is 1 - a_v a_r cos theta cos phi).
ABAR_MAX = 0.999

#: wbar range of the sampled tongue's own edges: the range its tip is searched over
#: (`stability.sampled.sampled_tip`).
SAMPLED_WBAR_RANGE = (0.3, 3.0)


def _bautin_key(beta, f_r, dt, split, delay_steps, velocity, beta_r, tol, n_scan) -> str:
    import hashlib
    import json
    from pathlib import Path

    here = Path(__file__).resolve()
    h = hashlib.sha256()
    for name in ("criticality.py", "sampled.py", "step.py", "tongue.py", "_cubic_forms.py"):
        h.update(here.with_name(name).read_bytes())
    h.update(
        json.dumps(
            [beta, f_r, dt, split.to_dict(), delay_steps, velocity, beta_r, tol, n_scan]
        ).encode()
    )
    return h.hexdigest()[:32]


def _bautin_cache(key):
    """Cached Bautin points of `tongue_bautin` (JSON in the user's cache folder), or None."""
    import json

    from ._derived_cache import cache_dir

    try:
        d = json.loads((cache_dir() / f"bautin-{key}.json").read_text())
        return [BautinPoint(str(b["edge"]), float(b["abar"]), float(b["wbar"])) for b in d]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _bautin_store(key, points) -> None:
    import json
    import os

    from ._derived_cache import cache_dir

    try:
        folder = cache_dir()
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f"bautin-{key}.json.{os.getpid()}.tmp"
        tmp.write_text(json.dumps([b.to_dict() for b in points]))
        os.replace(tmp, folder / f"bautin-{key}.json")
    except OSError:
        pass  # no writable cache folder: computed each time


def tongue_bautin(
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    dt=0.0,
    *,
    split: CouplingSplit | None = None,
    delay_steps=0,
    velocity="state",
    beta_r=None,
    tol=1e-6,
    n_scan=None,
    cache=True,
) -> list:
    """Bautin points of the tongue over its own range, whatever rows are asked.

    Along each edge, from the tongue's tip (the closed-form tip of the
    continuous tongue, `stability.tongue.tongue_tip`; the sampled tip of
    `stability.sampled.sampled_tip` when dt > 0) to abar = `ABAR_MAX`, l1 is
    scanned on ``n_scan`` rows and every sign change refined in abar to
    ``tol`` (bisection for the continuous model; Brent's method on l1 along
    the sampled edge, each edge point by `stability.sampled_edges_many`).
    The sampled edges are those in the range the sampled tip is searched
    over (`SAMPLED_WBAR_RANGE`), the continuous ones anywhere. The result
    is cached in the user's cache folder (keyed by the parameters and the
    code of the theory), so that a repeated request costs a file read.

    Parameters
    ----------
    beta, f_r, dt, split, delay_steps, velocity, beta_r
        As in `tongue_criticality`.
    tol : float
        Tolerance in abar.
    n_scan : int, optional
        Rows of the scan (default 200 continuous, 60 sampled).
    cache : bool
        Read and write the cache.

    Returns
    -------
    list of BautinPoint
        Sorted by edge ("low" first) and abar.
    """
    split = split or CouplingSplit()
    dt = check_nonnegative("dt", dt)
    n_scan = int(n_scan or (60 if dt > 0 else 200))
    key = _bautin_key(beta, f_r, dt, split, delay_steps, velocity, beta_r, tol, n_scan)
    if cache:
        hit = _bautin_cache(key)
        if hit is not None:
            return hit
    kw = (beta, f_r, dt, delay_steps, velocity, beta_r)
    out = []
    if dt == 0:
        from .tongue import tongue_tip

        tip = tongue_tip(beta, f_r, beta_r=beta_r).abar
        rows = np.linspace(tip * (1 + 1e-6) + 1e-9, ABAR_MAX, n_scan)
        res = tongue_criticality(
            rows,
            beta,
            f_r,
            0.0,
            split=split,
            beta_r=beta_r,
            wbar_min=1e-6,
            wbar_max=1e6,
            bautin_tol=tol,
            bautin_over="rows",
        )
        out = list(res.bautin)
    else:
        from scipy.optimize import brentq

        from .sampled import sampled_boundaries, sampled_edges_many, sampled_tip

        wmin, wmax = SAMPLED_WBAR_RANGE
        tip = sampled_tip(beta, f_r, dt, delay_steps=delay_steps, velocity=velocity, beta_r=beta_r)
        if math.isfinite(tip.abar) and tip.abar < ABAR_MAX:
            rows = np.linspace(tip.abar * (1 + 1e-6) + 1e-9, ABAR_MAX, n_scan)
            ref = sampled_boundaries(
                rows[:: max(1, n_scan // 12)],
                beta,
                f_r,
                dt,
                delay_steps=delay_steps,
                velocity=velocity,
                beta_r=beta_r,
                wbar_min=wmin,
                wbar_max=wmax,
            )

            def edges(a):
                e = sampled_edges_many(
                    a,
                    [beta],
                    [f_r],
                    dt,
                    delay_steps=delay_steps,
                    velocity=velocity,
                    beta_r=None if beta_r is None else [beta_r],
                    reference=ref,
                    wbar_min=wmin,
                    wbar_max=wmax,
                )
                return e.wbar_low[0], e.wbar_high[0]

            def l1_of(edge, a):
                lo, hi = edges(np.array([a]))
                wb = lo if edge == "low" else hi
                av, ar = split.couplings(np.array([a]))
                return float(_coefficients(wb, av, ar, *kw).l1[0]), float(wb[0])

            lo, hi = edges(rows)
            av, ar = split.couplings(rows)
            for edge, wb in (("low", lo), ("high", hi)):
                l1 = _coefficients(wb, av, ar, *kw).l1
                for i in range(rows.size - 1):
                    if not (np.isfinite(l1[i]) and np.isfinite(l1[i + 1])):
                        continue
                    if l1[i] * l1[i + 1] >= 0:
                        continue

                    def f(a, edge=edge):
                        v = l1_of(edge, a)[0]
                        return v if math.isfinite(v) else 0.0

                    a0 = brentq(f, rows[i], rows[i + 1], xtol=tol)
                    out.append(BautinPoint(edge, float(a0), l1_of(edge, a0)[1]))
    out.sort(key=lambda b: (b.edge != "low", b.abar))
    if cache:
        _bautin_store(key, out)
    return out


def bautin_points(
    ratios,
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    *,
    abar_max=0.999,
    n_rows=200,
    beta_r=None,
) -> dict:
    """Bautin points of the continuous tongue against the split ratio a_r / a_v.

    Parameters
    ----------
    ratios : array_like
        Split ratios a_r / a_v (> 0), each held fixed along the edges.
    beta, f_r, beta_r
        As in `tongue_criticality`.
    abar_max : float
        Rows are searched from the tip to this abar.
    n_rows : int
        Rows of the scan before refinement.

    Returns
    -------
    dict
        ratio -> list of BautinPoint.
    """
    from .tongue import tongue_tip

    tip = tongue_tip(beta, f_r, beta_r=beta_r)
    rows = np.linspace(tip.abar * (1 + 1e-6) + 1e-9, abar_max, int(n_rows))
    out = {}
    for r in np.atleast_1d(np.asarray(ratios, dtype=float)):
        res = tongue_criticality(
            rows,
            beta,
            f_r,
            0.0,
            split=CouplingSplit(ratio=float(r)),
            beta_r=beta_r,
            wbar_min=1e-6,
            wbar_max=1e6,
            bautin_over="rows",
        )
        out[float(r)] = res.bautin
    return out


# ----------------------------------------------------------------------------
# periodic orbits of the continuous model by shooting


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
