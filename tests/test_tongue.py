"""Continuous tongue: closed form against quartic roots and python-control."""

import math

import control
import numpy as np
import pytest
from conftest import random_parameter_sets

from stability import (
    classify,
    critical_abar,
    critical_wbar,
    derive,
    gain_margin_abar,
    loop_transfer_function,
    quartic_roots,
)
from stability.symbolic import SYMBOLS


def _max_re(w, a, bv, f, br):
    return quartic_roots(w, a, bv, f, beta_r=br).real.max()


def test_closed_form_against_quartic_roots_both_sides():
    # Independent truth: numpy.roots of the quartic, 1e-6 relative either side.
    checked = 0
    for bv, br, f, w in random_parameter_sets(40, seed=1):
        ac = float(critical_abar(w, bv, f, beta_r=br))
        if not 0 < ac < 0.99:
            continue
        assert _max_re(w, ac * (1 - 1e-6), bv, f, br) < 0
        assert _max_re(w, ac * (1 + 1e-6), bv, f, br) > 0
        checked += 1
    assert checked == 40  # every set of these seeds has a critical coupling below 0.99


def test_critical_wbar_against_quartic_roots_both_sides():
    checked = 0
    for bv, br, f, _ in random_parameter_sets(25, seed=2):
        b = critical_wbar([0.25, 0.35], bv, f, beta_r=br, wbar_min=1e-3, wbar_max=1e3)
        for i, a in enumerate(b.abar):
            for edge, inside in ((b.wbar_low[i], +1), (b.wbar_high[i], -1)):
                if not np.isfinite(edge):
                    continue  # a row below the tip, or an edge beyond the range
                assert _max_re(edge * (1 + inside * 1e-6), a, bv, f, br) > 0
                assert _max_re(edge * (1 - inside * 1e-6), a, bv, f, br) < 0
                checked += 1
    assert checked == 92  # of the 25 x 2 x 2 edges, the finite ones (these seeds: 92)


def test_gain_margin_equals_critical_coupling():
    # python-control: abar_c^2 is the gain margin of s^4 / (P_r P_v).
    for bv, br, f, w in random_parameter_sets(15, seed=4):
        assert gain_margin_abar(w, bv, f, beta_r=br) == pytest.approx(
            float(critical_abar(w, bv, f, beta_r=br)), rel=1e-6
        )


def test_python_control_closed_loop_poles_are_the_quartic_roots():
    for bv, br, f, w in random_parameter_sets(6, seed=9):
        a = 0.23
        cl = control.feedback(a * a * loop_transfer_function(w, bv, f, beta_r=br), 1)
        # closed-loop poles: zeros of P_r P_v + abar^2 s^4
        poles = np.sort_complex(control.poles(cl))
        roots = np.sort_complex(quartic_roots(w, a, bv, f, beta_r=br))
        np.testing.assert_allclose(poles, roots, rtol=1e-6)


def test_paper_fig2_points():
    # Paper, Fig. 2 caption: (0.98, 0.19) Region I, (0.72, 0.22) Region II.
    c = classify([0.98, 0.72], [0.19, 0.22])
    assert list(c.region) == ["I", "II"]
    assert c.unstable[0] and not c.unstable[1]


def test_classify_grid_broadcasts():
    w = np.linspace(0.3, 3, 50)[None, :]
    a = np.linspace(0, 0.4, 30)[:, None]
    c = classify(w, a)
    assert c.unstable.shape == (30, 50)
    # row by row, the unstable points are exactly those between the edges
    b = critical_wbar(a.ravel())
    for i in range(30):
        lo, hi = b.wbar_low[i], b.wbar_high[i]
        expect = (w.ravel() > lo) & (w.ravel() < hi) if np.isfinite(lo) else np.zeros(50, bool)
        np.testing.assert_array_equal(c.unstable[i], expect)


def test_edge_reasons():
    b = critical_wbar([0.01, 0.2, 0.9, 1.0, 1.5])
    assert b.edge == ["below_tip", None, "beyond_range", "unbounded", "unbounded"]
    rows = b.rows()
    assert rows[0]["wbar_low"] is None and rows[3]["wbar_high"] is None


def test_small_damping_limit_and_the_undamped_system():
    # Limit beta -> 0 of the damped boundary is (1 - w^2)^2 / (1 + w^2)^2, but
    # the undamped system is stable (roots on the imaginary axis) up to
    # (1 - w^2)^2 / (4 w^2), which is larger: infinitesimal damping
    # destabilises (a destabilisation paradox; docs/theory.md).
    d = derive()
    w = 0.8
    lim = float(d.damped_limit_abar_c2.subs(SYMBOLS["wbar"], w))
    und = float(d.undamped_abar_c2.subs(SYMBOLS["wbar"], w))
    assert lim == pytest.approx((1 - w * w) ** 2 / (1 + w * w) ** 2)
    assert und == pytest.approx((1 - w * w) ** 2 / (4 * w * w))
    assert lim < und
    for beta in (1e-2, 1e-3, 1e-4):
        assert float(critical_abar(w, beta)) ** 2 == pytest.approx(lim, rel=20 * beta)
    a_mid = math.sqrt(0.5 * (lim + und))
    r0 = quartic_roots(w, a_mid, 0.0, 1.57)
    assert np.abs(r0.real).max() < 1e-8 * np.abs(r0).max()  # undamped: marginal, oscillatory
    assert quartic_roots(w, a_mid, 1e-4, 1.57).real.max() > 0  # tiny damping: unstable
    a_above = math.sqrt(1.2 * und)
    assert quartic_roots(w, a_above, 0.0, 1.57).real.max() > 1e-3  # flutter
