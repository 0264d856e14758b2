"""The measurement noise's compression of measured growth rates, against the loop itself.

The classifier's envelope (half peak-to-peak amplitude in blocks of about a second)
carries the noise's excess, so that a decaying run near an edge measures its rate
compressed towards zero, the more the smaller it is
(`ident.tongue_envelope.noise_compression`, kappa = 1 - c sigma / X). c = 2.66 was
fitted on runs of another truth (f_r 1.55 Hz, beta 0.35 1/s, no latency) at noise 1, 2
and 4 mrad; these runs are of the first truth of benchmarks/bench_ident.py (f_r 1.60 Hz,
beta 0.60 1/s, one sample of latency) at 3 mrad, a level the fit did not see.
"""

import math

import numpy as np
from conftest import sim_finals

from ident import TongueData
from ident.tongue_envelope import NOISE_EXCESS, noise_compression
from ident.tongue_model import GROWTH_MODEL_SE, _Model
from stability import sampled_boundaries
from stability.sampled_many import spectral_radius_many

F_NOM, B_NOM, DT = 1.57, 0.45, 0.035
F_TRUE, B_TRUE, DELAY, NOISE = 1.60, 0.60, 1, 3e-3


def test_compression_is_one_without_noise_and_follows_its_formula():
    x = np.array([0.01, 0.03, np.nan, 0.0, 1e-4])
    np.testing.assert_array_equal(noise_compression(x, None), 1.0)
    np.testing.assert_array_equal(noise_compression(x, 0.0), 1.0)
    k = noise_compression(x, 2e-3)
    np.testing.assert_allclose(k[:2], 1.0 - NOISE_EXCESS * 2e-3 / x[:2], rtol=1e-15)
    assert k[2] == 1.0 and k[3] == 1.0  # no X: no compression
    assert k[4] == 0.0  # X far inside the noise: clipped at 0


def test_decaying_runs_measure_the_compressed_rate():
    # sim runs from phi0 = 0.03 rad at 0.003-0.03 outside both sampled edges of abar 0.25
    # and 0.4 (lever a_r = 1, 4096 counts dithered by the noise), three seeds: the runs that
    # enter by their rate (X above 6 sigma) scatter about kappa (ln(rho)/dt + Landau shift)
    # (kappa 1 for those measured growing), not about the uncompressed rate, which they
    # exceed on average (measured: mean z 0.82 uncompressed, 0.29 compressed, of 43 runs)
    W, A = [], []
    for abar in (0.25, 0.4):
        e = sampled_boundaries([abar], B_NOM, F_TRUE, DT, beta_r=B_TRUE, delay_steps=DELAY)
        off = np.array([0.003, 0.006, 0.01, 0.015, 0.02, 0.03])
        for w in np.r_[e.wbar_low[0] - off, e.wbar_high[0] + off] * F_TRUE / F_NOM:
            W += [w] * 3
            A += [abar] * 3
    cols = sim_finals(
        W,
        A,
        1.0,
        range(9000, 9000 + len(W)),
        true_f_r_hz=F_TRUE,
        true_beta_per_s=B_TRUE,
        actuator_delay_steps=DELAY,
        noise_rad=NOISE,
        counts_per_rev=4096,
    )
    W, A = np.array(W), np.array(A)
    d = TongueData(W, A, *cols[:3], B_NOM, F_NOM, DT, a_r=1.0, X_rad=cols[3], noise_rad=NOISE)
    m = _Model(d, DELAY, 1e-3, 3.0, 0.0, "growth")
    m.set_landau(np.array([F_TRUE / F_NOM - 1, math.log(B_TRUE / B_NOM), 0.0, -4.6, 0.0]))
    mm = m.gauss | m.cens
    gm = m.gauss[mm]
    lin = (
        np.log(
            spectral_radius_many(
                W[mm] * F_NOM / F_TRUE, A[mm], B_NOM, F_TRUE, DT, delay_steps=DELAY, beta_r=B_TRUE
            )
        )
        / DT
    )
    pred = (lin + m.landau)[gm]
    g = m.g[mm][gm]
    x = d.X_rad[mm][gm]
    s = np.sqrt(m.se[mm][gm] ** 2 + m.wander[gm] + GROWTH_MODEL_SE**2)
    keep = x > 6 * NOISE
    assert keep.sum() >= 40, keep.sum()
    z_none = ((g - pred) / s)[keep]
    z_comp = ((g - m.kappa[gm] * pred) / s)[keep]
    se_mean = 1.0 / math.sqrt(keep.sum())
    assert abs(z_comp.mean()) < 3 * se_mean, (z_comp.mean(), se_mean)
    assert z_none.mean() > 3 * se_mean, (z_none.mean(), se_mean)
