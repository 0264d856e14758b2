"""Uncertainty band: analytic sensitivities against sampling and differences."""

import numpy as np
import pytest

from stability import (
    boundary_band,
    boundary_sensitivities,
    critical_wbar,
    sampled_boundaries,
    sampled_sensitivities,
)


def test_analytic_sensitivities_against_finite_differences():
    a = np.array([0.2, 0.3, 0.4])
    b0 = critical_wbar(a)
    h = 1e-6
    for edge in ("wbar_low", "wbar_high"):
        s = boundary_sensitivities(getattr(b0, edge))
        db = getattr(critical_wbar(a, 0.45 + h), edge) - getattr(critical_wbar(a, 0.45 - h), edge)
        df = getattr(critical_wbar(a, 0.45, 1.57 + h), edge) - getattr(
            critical_wbar(a, 0.45, 1.57 - h), edge
        )
        np.testing.assert_allclose(s.d_beta, db / (2 * h), rtol=1e-5)
        np.testing.assert_allclose(s.d_f, df / (2 * h), rtol=1e-5)


def test_linear_band_agrees_with_sampling_away_from_the_tip():
    # Small sigmas: linear propagation must match the Monte-Carlo spread.
    a = np.array([0.2, 0.3, 0.4])
    band = boundary_band(a, sigma_beta=0.02, sigma_f=0.01, n_samples=20000, seed=1)
    np.testing.assert_allclose(band.wbar_low_sigma, band.wbar_low_sigma_sampled, rtol=0.05)
    np.testing.assert_allclose(band.wbar_high_sigma, band.wbar_high_sigma_sampled, rtol=0.05)
    assert band.linear_valid.all()


def test_linear_propagation_fails_near_the_tip_with_the_papers_sigma():
    # Paper: beta = 0.45 +- 0.2; the tip abar = 2 beta / omega_0 then spans
    # 0.05 .. 0.13 at +-1 sigma, so rows near it cannot be linearised.
    a = np.array([0.1, 0.12, 0.3, 0.4])
    band = boundary_band(a, sigma_beta=0.2, sigma_f=0.01, seed=0)
    assert not band.linear_valid[0] and not band.linear_valid[1]
    assert band.no_edge_fraction[0] > 0.2
    assert band.linear_valid[2] and band.linear_valid[3]
    assert 0.12 < band.valid_above_abar <= 0.3


def test_sampled_sensitivities_predict_shifted_edges():
    a = [0.25, 0.35]
    b = sampled_boundaries(a, dt=0.035)
    lo, hi = sampled_sensitivities(b)
    # shifts small enough that the curvature term (~1e-6) stays below atol
    db, df = 2e-3, 2e-3
    shifted = sampled_boundaries(a, beta=0.45 + db, dt=0.035)
    np.testing.assert_allclose(shifted.wbar_low, b.wbar_low + lo.d_beta * db, atol=1e-5)
    np.testing.assert_allclose(shifted.wbar_high, b.wbar_high + hi.d_beta * db, atol=1e-5)
    shifted = sampled_boundaries(a, f_r=1.57 + df, dt=0.035)
    np.testing.assert_allclose(shifted.wbar_low, b.wbar_low + lo.d_f * df, atol=1e-5)
    np.testing.assert_allclose(shifted.wbar_high, b.wbar_high + hi.d_f * df, atol=1e-5)


def test_negative_sigma_refused():
    with pytest.raises(ValueError, match="sigma-beta"):
        boundary_band([0.3], sigma_beta=-1.0)


def test_sampled_band_samples_the_sampled_tongue():
    """The band of the sampled tongue (dt = 35 ms, delay 1) draws its Monte Carlo from
    the same tongue: with small sigmas the linear band (sampled sensitivities) and
    the Monte-Carlo [16, 84] percentiles agree; the continuous tongue's would not."""
    from stability import TongueRequest, compute_tongue

    req = TongueRequest(
        dt=0.035, delay_steps=1, abar=np.array([0.25, 0.35]), sigma_beta=0.03, sigma_f=0.003
    )
    r = compute_tongue(req)
    band = r.band
    assert band.monte_carlo == "sampled" and band.n_samples == 400
    assert band.linear_valid.all()
    for edge, sig, pct in (
        (band.boundary.wbar_low, band.wbar_low_sigma, band.wbar_low_band),
        (band.boundary.wbar_high, band.wbar_high_sigma, band.wbar_high_band),
    ):
        half = 0.5 * (pct[:, 1] - pct[:, 0])
        np.testing.assert_allclose(half, sig, rtol=0.15)  # 400 draws: ~4 % noise on a width
        assert np.all(np.abs(0.5 * (pct[:, 0] + pct[:, 1]) - edge) < 0.2 * sig)
    # the continuous tongue's sampled spread is much narrower at the upper edge
    assert np.all(r.continuous_band.wbar_high_sigma < 0.5 * band.wbar_high_sigma)
    d = r.to_dict()
    row = d["boundaries"][1]
    assert row["wbar_high_band"] == pytest.approx(list(band.wbar_high_band[1]))
    assert d["band_monte_carlo"] == {"tongue": "sampled", "n_samples": 400, "percentiles": [16, 84]}
