"""The symbolic derivation against independent numerics."""

import math

import numpy as np
import pytest
import sympy as sp
from conftest import random_parameter_sets
from scipy.optimize import minimize_scalar

from stability import (
    ERRATA,
    DampingModel,
    LoopParameters,
    boundary_frequency,
    critical_abar,
    critical_wbar,
    derive,
    linear_state_matrix,
    numeric_linearisation,
    quartic_coefficients,
    quartic_roots,
    tongue_tip,
)
from stability.symbolic import SYMBOLS


def test_polynomial_matches_numeric_linearisation_of_eqs_3_4():
    # Independent truth: finite-difference Jacobian of the nonlinear
    # right-hand side (eqs. 3/4 with continuous coupling), its characteristic
    # polynomial from numpy.poly.
    for bv, br, f, w in random_parameter_sets(12):
        av, ar = 0.13 + 0.2 * bv / 1.5, 0.05 + 0.3 * br / 1.5
        p = LoopParameters(
            wbar=w, a_v=av, a_r=ar, beta_v_per_s=bv, f_r_hz=f, damping_r=DampingModel(br)
        )
        jac = numeric_linearisation(p)
        char_num = np.poly(jac)  # monic
        c = quartic_coefficients(w, math.sqrt(av * ar), bv, f, beta_r=br)
        np.testing.assert_allclose(char_num, c / c[0], rtol=1e-6, atol=1e-6 * abs(c[-1] / c[0]))
        # and the symbolic (5), (6) state matrix agrees with the Jacobian
        np.testing.assert_allclose(linear_state_matrix(p), jac, rtol=1e-7, atol=1e-7)


def test_coupling_enters_only_through_abar_squared():
    d = derive()
    assert d.coupling_through_abar2
    # numerically too: same abar, different split, same roots
    r1 = np.sort_complex(
        np.linalg.eigvals(linear_state_matrix(LoopParameters(wbar=1.1, a_v=0.3, a_r=0.12)))
    )
    r2 = np.sort_complex(
        np.linalg.eigvals(linear_state_matrix(LoopParameters(wbar=1.1, a_v=0.06, a_r=0.6)))
    )
    np.testing.assert_allclose(r1, r2, rtol=1e-10)


def test_printed_quartic_differs_from_derived_one():
    # The paper prints gamma^2 where the derivation gives gamma.
    d = derive()
    assert sp.simplify(d.paper_difference) != 0
    s, w, w0, b = SYMBOLS["s"], SYMBOLS["wbar"], SYMBOLS["omega_0"], SYMBOLS["beta"]
    gamma = w0**2 * (1 + w**2)
    diff = sp.expand(d.paper_difference - (gamma - gamma**2) * (s**2 + 2 * b * s))
    assert diff == 0
    assert any("gamma" in e.printed for e in ERRATA)


def test_hurwitz_delta3_sign_matches_eigenvalues():
    d = derive()
    f = sp.lambdify([SYMBOLS[k] for k in ("wbar", "abar", "beta_v", "beta_r", "omega_0")], d.delta3)
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(200):
        w, a = rng.uniform(0.4, 2.0), rng.uniform(0.0, 0.6)
        bv, br, f_r = rng.uniform(0.05, 1.0), rng.uniform(0.05, 1.0), rng.uniform(0.5, 3)
        re = quartic_roots(w, a, bv, f_r, beta_r=br).real.max()
        if abs(re) < 1e-6:
            continue  # on the boundary: the sign is not decided
        assert (f(w, a, bv, br, 2 * math.pi * f_r) > 0) == (re < 0)
        checked += 1
    assert checked == 200  # no draw of this seed falls within 1e-6 of the boundary


def test_tip_is_the_minimum_of_the_critical_coupling():
    for bv, br, f, _ in random_parameter_sets(8, seed=11):
        tip = tongue_tip(bv, f, beta_r=br)
        res = minimize_scalar(
            lambda w, bv=bv, f=f, br=br: critical_abar(w, bv, f, beta_r=br),
            bounds=(0.3, 3),
            method="bounded",
            options={"xatol": 1e-10},
        )
        assert tip.abar == pytest.approx(float(res.fun), rel=1e-7)
        assert tip.wbar == pytest.approx(float(res.x), abs=1e-4)


def test_equal_damping_tip_closed_form():
    # abar_tip = 2 b sqrt(1 - b^2), wbar_tip^2 = (1 + 2 b^2) / (1 - 2 b^2), b = beta / omega_0
    beta, f = 0.45, 1.57
    b = beta / (2 * math.pi * f)
    tip = tongue_tip(beta, f)
    assert tip.abar == pytest.approx(2 * b * math.sqrt(1 - b * b), rel=1e-12)
    assert tip.wbar == pytest.approx(math.sqrt((1 + 2 * b * b) / (1 - 2 * b * b)), rel=1e-12)


def test_boundary_frequency_is_the_imaginary_root_on_the_boundary():
    for bv, br, f, w in random_parameter_sets(8, seed=5):
        ac = float(critical_abar(w, bv, f, beta_r=br))
        roots = quartic_roots(w, ac, bv, f, beta_r=br)
        k = np.argmin(np.abs(roots.real))
        assert abs(roots[k].real) < 1e-6 * abs(roots[k])
        assert abs(roots[k].imag) == pytest.approx(
            float(boundary_frequency(w, bv, f, beta_r=br)), rel=1e-7
        )


def test_abar_to_one_limits():
    d = derive()
    lim = d.abar_to_one["wbar_low"]
    beta, f = 0.45, 1.57
    val = float(lim.subs({SYMBOLS["beta"]: beta, SYMBOLS["omega_0"]: 2 * math.pi * f}))
    b = critical_wbar([1 - 1e-9], beta, f, wbar_min=1e-6, wbar_max=1e12)
    assert b.wbar_low[0] == pytest.approx(val, rel=1e-6)
    assert b.wbar_high[0] > 1e3
    assert d.abar_to_one["wbar_high"] == sp.oo
    assert critical_wbar([1.0], beta, f).edge[0] == "unbounded"


def test_text_and_latex_forms():
    d = derive()
    txt, tex = d.as_text(), d.as_latex()
    assert "abar" in txt["polynomial"] and "s**4" in txt["polynomial"]
    assert r"\bar" in tex["polynomial"] or "abar" in tex["polynomial"]
    assert txt["boundary_omega_equal_damping"].startswith("omega_0")
