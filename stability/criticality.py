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

The same coefficients of the sampled loop are `stability.sampled_hopf`; l1
along the edges and the Bautin points `stability.onset`; periodic orbits by
shooting `stability.orbits`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .paper import PAPER, check_nonnegative, check_positive

__all__ = [
    "HopfCoefficients",
    "derive_cubic",
    "generate_cubic_source",
    "hopf_coefficients",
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
    # a submodule import, not ``from . import``: the package's lazy __getattr__ would
    # look the name up in every module first, importing sympy with stability.symbolic
    import importlib

    g = importlib.import_module(f"{__package__}._cubic_forms")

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


#: names that moved to the modules of their stage, still importable from here
_MOVED = {
    "sampled_hopf_coefficients": "sampled_hopf",
    "BautinPoint": "onset",
    "CriticalityResult": "onset",
    "tongue_criticality": "onset",
    "bautin_points": "onset",
    "PeriodicOrbit": "orbits",
    "periodic_orbit": "orbits",
    "CouplingSplit": "model",
}


def __getattr__(name):
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(f"{__package__}.{_MOVED[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
