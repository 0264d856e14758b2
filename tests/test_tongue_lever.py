"""The lever's split of abar in the identification's growth model, against the loop itself.

The linear edges depend on abar = sqrt(a_v a_r) alone; the cubic coefficient and
the noise's kick of the critical mode depend on how abar is split (the virtual
pendulum's share of the motion grows with a_v). A campaign run with the lever
a_r = 1 (a_v = abar^2) and a model that took a_v = a_r = abar predicted rates
too low by up to 8.5e-3 1/s at the lower edge of abar 0.25, and the adaptive
campaigns' f_r came out 0.09-0.16 % low (benchmarks/bench_ident.py, seeds 1-8).
"""

import math

import numpy as np
import pytest
from conftest import sim_finals

from ident import TongueData
from ident.tongue_envelope import true_lever
from ident.tongue_model import _Model
from stability import sampled_boundaries
from stability.model import split_couplings
from stability.sampled_many import spectral_radius_many

F_NOM, B_NOM, DT = 1.57, 0.45, 0.035
#: the second truth of benchmarks/bench_ident.py: f_r 1.55 Hz, beta 0.35 1/s, no latency
F_TRUE, B_TRUE = 1.55, 0.35


def test_true_lever_is_the_toolkits_split_with_the_levers_scale():
    a = np.array([0.0, 0.25, 0.4])
    av, ar = true_lever(a, 2.0, None, 1.0)
    want_v, want_r = split_couplings(a, 1.0)
    np.testing.assert_array_equal(av, want_v)
    np.testing.assert_array_equal(ar, 2.0 * want_r)
    av, ar = true_lever(a, 1.0)
    np.testing.assert_array_equal(av, a)
    np.testing.assert_array_equal(ar, a)
    av, ar = true_lever(a, 1.0, 0.05, None)
    np.testing.assert_allclose(av * ar, a**2, rtol=1e-15)


@pytest.mark.parametrize("a_r", [1.0, None])
def test_near_edge_rates_are_predicted_with_the_campaigns_own_split(a_r):
    # noise-free sim runs from phi0 = 0.03 rad just outside and at the lower edge of abar
    # 0.25 (the truth's own sampled edge), made with the lever a_r (None: a_v = a_r =
    # abar): each rate that enters by its value is the rest state's ln(rho)/dt plus the
    # cubic terms' shift at the run's amplitude (ident.tongue_envelope.landau_shift)
    # within 4 of the classifier's SE, when the model is given the campaign's lever; with
    # the other split the residuals are larger: by more than 10 SE in a run of the lever
    # a_r = 1 (a_v = abar^2 = 0.0625, against 0.25 assumed), and more than three times the
    # right split's in the symmetric campaign (whose runs' shift is small at 0.03 rad)
    abar = 0.25
    e = sampled_boundaries([abar], B_NOM, F_TRUE, DT, beta_r=B_TRUE)
    W = e.wbar_low[0] * F_TRUE / F_NOM + np.array([-0.004, -0.002, 0.0])
    cols = sim_finals(
        W, [abar] * W.size, a_r, range(W.size), true_f_r_hz=F_TRUE, true_beta_per_s=B_TRUE
    )
    other = None if a_r is not None else 1.0
    resid = {}
    for split in (a_r, other):
        d = TongueData(W, [abar] * 3, *cols[:3], B_NOM, F_NOM, DT, a_r=split, X_rad=cols[3])
        m = _Model(d, 0, 1e-3, 3.0, 0.0, "growth")
        assert m.gauss.all()  # every run enters by its rate
        m.set_landau(np.array([F_TRUE / F_NOM - 1, math.log(B_TRUE / B_NOM), 0.0, -4.6, 0.0]))
        lin = (
            np.log(spectral_radius_many(W * F_NOM / F_TRUE, abar, B_NOM, F_TRUE, DT, beta_r=B_TRUE))
            / DT
        )
        resid[split] = (m.g - lin - m.landau) / m.se
    assert np.all(np.abs(resid[a_r]) < 4.0), resid
    worst = np.max(np.abs(resid[other]))
    assert worst > (10.0 if a_r == 1.0 else 3.0 * np.max(np.abs(resid[a_r]))), resid
