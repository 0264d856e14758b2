"""Symbolic derivation of the Arnold tongue from the linearised eqs. (5), (6).

Starting from the linearised equations of motion (paper, eqs. 5 and 6)

.. math::
    \\ddot\\theta + 2\\beta_r\\dot\\theta + \\omega_0^2\\theta - a_r\\ddot\\phi = 0,\\qquad
    \\ddot\\phi + 2\\beta_v\\dot\\phi + \\bar\\omega^2\\omega_0^2\\phi + a_v\\ddot\\theta = 0,

the Laplace transform gives a 2x2 polynomial matrix whose determinant is the
characteristic polynomial

.. math:: (1+\\bar a^2)s^4 + 2(\\beta_r+\\beta_v)s^3
          + (4\\beta_r\\beta_v + \\omega_0^2(1+\\bar\\omega^2))s^2
          + 2\\omega_0^2(\\beta_r\\bar\\omega^2+\\beta_v)s + \\bar\\omega^2\\omega_0^4 .

The Routh-Hurwitz conditions for this quartic reduce (all coefficients being
positive) to the single determinant Delta_3 = a3 a2 a1 - a4 a1^2 - a3^2 a0 > 0,
which is linear in abar^2 and quadratic in wbar^2: hence closed forms for the
critical coupling abar_c(wbar), the two critical ratios wbar_c(abar), the tip,
and the frequency on the boundary, sqrt(a1 / a3).

Everything is derived here, once, by sympy; `stability.tongue` evaluates the
same expressions numerically (through `sympy.lambdify`), so the tongue formula
has a single source.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import sympy as sp

__all__ = ["Derivation", "derive", "SYMBOLS", "ERRATA", "Erratum"]

s = sp.Symbol("s")
t = sp.Symbol("t", real=True)
beta_v, beta_r, beta = sp.symbols("beta_v beta_r beta", positive=True)
omega0 = sp.Symbol("omega_0", positive=True)
wbar = sp.Symbol("wbar", positive=True)
a_v, a_r = sp.symbols("a_v a_r", nonnegative=True)
abar = sp.Symbol("abar", nonnegative=True)
u = sp.Symbol("u", positive=True)  # u = wbar^2

SYMBOLS = {
    "s": s,
    "t": t,
    "beta_v": beta_v,
    "beta_r": beta_r,
    "beta": beta,
    "omega_0": omega0,
    "wbar": wbar,
    "a_v": a_v,
    "a_r": a_r,
    "abar": abar,
    "u": u,
}


@dataclass(frozen=True)
class Erratum:
    """A place where the paper's printed text and the derivation disagree."""

    where: str
    printed: str
    derived: str
    note: str


ERRATA = (
    Erratum(
        where="quartic after eq. (6)",
        printed="(1+abar^2) r^4 + 4 beta r^3 + (4 beta^2 + gamma^2) r^2 + 2 beta gamma^2 r "
        "+ wbar^2 omega_0^4, gamma = omega_0^2 (1 + wbar^2)",
        derived="(1+abar^2) r^4 + 4 beta r^3 + (4 beta^2 + gamma) r^2 + 2 beta gamma r "
        "+ wbar^2 omega_0^4",
        note="gamma appears squared in the r^2 and r^1 coefficients; gamma has units 1/s^2, so "
        "gamma^2 is dimensionally wrong there. The same typo is in the fourth-order ODE.",
    ),
    Erratum(
        where="stability criterion after the quartic",
        printed="if, for all i, lambda_i < 0 ... the solution is no longer bounded: theta(t) -> 0",
        derived="stable iff Re(lambda_i) < 0 for all i; one Re(lambda_i) > 0 makes theta(t) "
        "grow without bound (it does not tend to 0)",
        note="the roots are complex; 'lambda_i < 0' must read Re(lambda_i) < 0, and the "
        "unbounded case should say theta does not tend to 0.",
    ),
    Erratum(
        where="initial conditions of the fourth-order equation",
        printed="theta^(4) = theta^(3) = theta'' = 0 at t = 0",
        derived="a fourth-order ODE takes theta, theta', theta'', theta''' at t = 0; the "
        "experiment starts from theta = theta' = 0, phi = phi_0, phi' = 0",
        note="theta^(4) is not an initial condition; the stability boundary does not depend on "
        "initial conditions anyway.",
    ),
    Erratum(
        where="parameter values",
        printed="omega_r = 1.57 +- 0.01 s^-1, omega_0 = 2 pi omega_r",
        derived="f_r = omega_r = 1.57 Hz (cycles per second), omega_0 = 9.86 rad/s",
        note="with omega_0 = 2 pi omega_r, omega_r is a frequency in Hz; a 15.37 cm rod "
        "swinging about its end has f = sqrt(3 g / 2 l) / 2 pi = 1.556 Hz, consistent.",
    ),
    Erratum(
        where="definition of X",
        printed="X = max(theta)",
        derived="X = max |theta| over t >= 25 s",
        note="the amplitude of a symmetric oscillation; the sign convention of theta is "
        "immaterial.",
    ),
    Erratum(
        where="simulation of the real pendulum, text after eq. (3)",
        printed="the velocity is calculated using the position at the previous time step",
        derived="default: the simulated real pendulum carries its own velocity in its "
        "integrator state; option velocity='difference' resets it to "
        "(theta_n - theta_{n-1}) / dt before each step",
        note="read literally, the backward difference lags the true velocity by dt/2 every "
        "step, which acts as a large negative damping and moves the sampled tongue far from "
        "the paper's Fig. 3 (numbers in docs/theory.md); the default follows a real "
        "pendulum, which has its own velocity.",
    ),
)


@dataclass(frozen=True)
class Derivation:
    """The symbolic results, as sympy expressions.

    Symbols: see `SYMBOLS` (beta_v, beta_r, omega_0, wbar, a_v, a_r, abar, s;
    ``beta`` for the equal-damping specialisation, ``u`` = wbar^2).

    Attributes
    ----------
    equations : tuple of sympy.Eq
        Eqs. (5) and (6) in theta(t), phi(t).
    system_matrix : sympy.Matrix
        The 2x2 polynomial matrix in s (Laplace transform of (5), (6)).
    polynomial : sympy.Poly
        Characteristic polynomial in s with a_v a_r replaced by abar^2.
    polynomial_av_ar : sympy.Expr
        The same before the replacement.
    coupling_through_abar2 : bool
        True when the polynomial depends on a_v, a_r only through a_v a_r.
    coefficients : tuple of sympy.Expr
        (a4, a3, a2, a1, a0), highest power first.
    hurwitz : tuple of sympy.Expr
        Hurwitz determinants Delta_1 .. Delta_4 (stable iff all > 0).
    delta3 : sympy.Expr
        a3 a2 a1 - a4 a1^2 - a3^2 a0, the one that changes sign.
    abar_c2 : sympy.Expr
        Critical abar^2 as a function of wbar (general beta_v, beta_r).
    abar_c2_equal : sympy.Expr
        The same for beta_v = beta_r = beta.
    wbar_c2_quadratic : tuple of sympy.Expr
        (q2, q1, q0): Delta_3 = q2 u^2 + q1 u + q0 with u = wbar^2, abar^2 a symbol.
    wbar_c_equal : tuple of sympy.Expr
        (wbar_low, wbar_high) for equal damping, functions of abar.
    tip_equal : tuple of sympy.Expr
        (wbar_tip, abar_tip) for equal damping.
    tip_abar2 : sympy.Expr
        abar_tip^2 for general damping (discriminant of the u-quadratic = 0).
    boundary_omega : sympy.Expr
        Angular frequency on the boundary, sqrt(a1 / a3) [rad/s].
    abar_to_one : dict
        Limits of the equal-damping edges as abar -> 1.
    undamped_abar_c2 : sympy.Expr
        Boundary of the undamped system (beta = 0, flutter: a double pair
        of imaginary roots): (1 - wbar^2)^2 / (4 wbar^2).
    damped_limit_abar_c2 : sympy.Expr
        lim beta -> 0 of abar_c2_equal: (1 - wbar^2)^2 / (1 + wbar^2)^2.
    paper_polynomial : sympy.Expr
        The quartic as printed in the paper (for the errata).
    paper_difference : sympy.Expr
        derived - printed, for equal damping.
    """

    equations: tuple
    system_matrix: sp.Matrix
    polynomial: sp.Poly
    polynomial_av_ar: sp.Expr
    coupling_through_abar2: bool
    coefficients: tuple
    hurwitz: tuple
    delta3: sp.Expr
    abar_c2: sp.Expr
    abar_c2_equal: sp.Expr
    wbar_c2_quadratic: tuple
    wbar_c_equal: tuple
    tip_equal: tuple
    tip_abar2: sp.Expr
    boundary_omega: sp.Expr
    abar_to_one: dict
    undamped_abar_c2: sp.Expr
    damped_limit_abar_c2: sp.Expr
    paper_polynomial: sp.Expr
    paper_difference: sp.Expr

    def as_text(self) -> dict:
        """Plain-text forms of the main results (a dict of str)."""
        return self._render(sp.sstr)

    def as_latex(self) -> dict:
        """LaTeX forms of the main results (a dict of str)."""
        return self._render(sp.latex)

    def _render(self, f) -> dict:
        eq = {beta_v: beta, beta_r: beta}
        wl, wh = self.wbar_c_equal
        wt, at = self.tip_equal
        return {
            "equations": [f(e) for e in self.equations],
            "polynomial": f(self.polynomial.as_expr()),
            "polynomial_equal_damping": f(sp.collect(self.polynomial.as_expr().subs(eq), s)),
            "coupling_through_abar2": self.coupling_through_abar2,
            "delta3": f(sp.factor(self.delta3)),
            "critical_abar2": f(sp.factor(self.abar_c2)),
            "critical_abar2_equal_damping": f(self.abar_c2_equal),
            "critical_wbar_low": f(wl),
            "critical_wbar_high": f(wh),
            "tip_wbar": f(wt),
            "tip_abar": f(at),
            "boundary_omega": f(self.boundary_omega),
            "boundary_omega_equal_damping": f(sp.simplify(self.boundary_omega.subs(eq))),
            "abar_to_one": {k: f(v) for k, v in self.abar_to_one.items()},
            "undamped_abar_c2": f(self.undamped_abar_c2),
            "damped_limit_abar_c2": f(self.damped_limit_abar_c2),
            "paper_polynomial": f(self.paper_polynomial),
            "paper_difference": f(sp.factor(self.paper_difference)),
        }


@functools.lru_cache(maxsize=1)
def derive() -> Derivation:
    """Derive the characteristic polynomial and the tongue in closed form.

    Returns
    -------
    Derivation
        Cached: the derivation runs once per process (about half a second).

    Notes
    -----
    Hurwitz: for a4 s^4 + a3 s^3 + a2 s^2 + a1 s + a0 with all a_i > 0 the
    conditions are Delta_2 = a3 a2 - a4 a1 > 0 and Delta_3 = a1 Delta_2 -
    a3^2 a0 > 0; the second implies the first, so the boundary is Delta_3 = 0
    (a pair of roots +-i sqrt(a1/a3) crossing the imaginary axis).
    """
    th = sp.Function("theta")(t)
    ph = sp.Function("phi")(t)
    eq5 = sp.Eq(th.diff(t, 2) + 2 * beta_r * th.diff(t) + omega0**2 * th - a_r * ph.diff(t, 2), 0)
    eq6 = sp.Eq(
        ph.diff(t, 2) + 2 * beta_v * ph.diff(t) + wbar**2 * omega0**2 * ph + a_v * th.diff(t, 2), 0
    )
    # Laplace transform with zero initial conditions: d/dt -> s.
    th_s, ph_s = sp.symbols("Theta Phi")

    def laplace(expr):
        e = expr.lhs
        rep = {}
        for k in (2, 1):
            rep[th.diff(t, k)] = s**k * th_s
            rep[ph.diff(t, k)] = s**k * ph_s
        e = e.subs(rep).subs({th: th_s, ph: ph_s})
        return sp.expand(e)

    l5, l6 = laplace(eq5), laplace(eq6)
    mat = sp.Matrix(
        [
            [l5.coeff(th_s), l5.coeff(ph_s)],
            [l6.coeff(th_s), l6.coeff(ph_s)],
        ]
    )
    char_avar = sp.expand(mat.det())
    # Coupling only through abar^2 = a_v a_r: substitute a_v = abar^2 / a_r.
    char = sp.expand(char_avar.subs(a_v, abar**2 / a_r))
    through = not char.has(a_r) and not char.has(a_v)
    poly = sp.Poly(char, s)
    a4, a3, a2, a1, a0 = poly.all_coeffs()
    d1 = a3
    d2 = sp.expand(a3 * a2 - a4 * a1)
    d3 = sp.expand(a1 * d2 - a3**2 * a0)
    d4 = sp.expand(a0 * d3)
    A = sp.Symbol("A", nonnegative=True)
    d3A = d3.subs(abar, sp.sqrt(A))
    abar_c2 = sp.factor(sp.solve(sp.Eq(d3A, 0), A)[0])
    eq = {beta_v: beta, beta_r: beta}
    abar_c2_equal = sp.factor(sp.simplify(abar_c2.subs(eq)))
    qpoly = sp.Poly(sp.expand(d3A.subs(wbar, sp.sqrt(u))), u)
    q2, q1, q0 = (sp.factor(c) for c in qpoly.all_coeffs())
    # Tip: double root in u, i.e. zero discriminant; quadratic in A.
    disc = sp.expand(q1**2 - 4 * q2 * q0)
    # Equal damping in closed form.
    ue = sp.Poly(sp.expand(d3A.subs(eq).subs(wbar, sp.sqrt(u))), u)
    e2, e1, e0 = ue.all_coeffs()
    de = sp.factor(sp.expand(e1**2 - 4 * e2 * e0))
    # de = 64 beta^4 omega_0^8 (A - 4 b^2 (1 - b^2)), b = beta/omega_0
    tip_A_equal = sp.factor(sp.solve(sp.Eq(de, 0), A)[0])
    u_lo = (-e1 - sp.sqrt(de)) / (2 * e2)
    u_hi = (-e1 + sp.sqrt(de)) / (2 * e2)
    # e2 = -4 beta^2 omega_0^4 (A - 1) > 0 for A < 1: u_lo < u_hi, and
    # Delta_3 < 0 (unstable) between them.
    wl = sp.sqrt(sp.simplify(u_lo.subs(A, abar**2)))
    wh = sp.sqrt(sp.simplify(u_hi.subs(A, abar**2)))
    tip_u = sp.simplify((-e1 / (2 * e2)).subs(A, tip_A_equal))
    tip_w = sp.sqrt(sp.factor(tip_u))
    tip_a = sp.sqrt(tip_A_equal)
    # The general tip: smallest non-negative root in A of the discriminant.
    # (the discriminant is linear in A: one root.)
    (tip_abar2,) = sp.solve(disc, A)
    tip_abar2 = sp.factor(tip_abar2)
    omega_b = sp.sqrt(sp.factor(a1 / a3))
    # abar -> 1 (equal damping): e2 -> 0, so u_hi -> oo and u_lo -> -e0 / e1.
    lim_lo = sp.sqrt(sp.factor((-e0 / e1).subs(A, 1)))
    lim_hi = sp.oo
    undamped = sp.factor(
        sp.solve(
            sp.Eq(
                sp.discriminant(
                    sp.expand(
                        char.subs({beta_r: 0, beta_v: 0})
                        .subs(s, sp.sqrt(sp.Symbol("z")))
                        .subs(abar, sp.sqrt(A))
                    ),
                    sp.Symbol("z"),
                ),
                0,
            ),
            A,
        )[0]
    )
    damped_limit = sp.factor(sp.limit(abar_c2_equal, beta, 0))
    gamma = omega0**2 * (1 + wbar**2)
    paper = (
        (1 + abar**2) * s**4
        + 4 * beta * s**3
        + (4 * beta**2 + gamma**2) * s**2
        + 2 * beta * gamma**2 * s
        + wbar**2 * omega0**4
    )
    diff = sp.expand(char.subs(eq) - paper)
    return Derivation(
        equations=(eq5, eq6),
        system_matrix=mat,
        polynomial=poly,
        polynomial_av_ar=char_avar,
        coupling_through_abar2=through,
        coefficients=(a4, a3, a2, a1, a0),
        hurwitz=(d1, d2, d3, d4),
        delta3=d3,
        abar_c2=abar_c2,
        abar_c2_equal=abar_c2_equal,
        wbar_c2_quadratic=(q2.subs(A, abar**2), q1.subs(A, abar**2), q0.subs(A, abar**2)),
        wbar_c_equal=(wl, wh),
        tip_equal=(tip_w, tip_a),
        tip_abar2=tip_abar2,
        boundary_omega=omega_b,
        abar_to_one={"wbar_low": lim_lo, "wbar_high": lim_hi},
        undamped_abar_c2=undamped,
        damped_limit_abar_c2=damped_limit,
        paper_polynomial=paper,
        paper_difference=diff,
    )
