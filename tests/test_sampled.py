"""Sampled-data tongue: from the step code, against simulation and dt -> 0."""

import math

import numpy as np
import pytest

from stability import (
    LoopParameters,
    critical_wbar,
    discrete_loop,
    initial_state,
    loop_matrix,
    sampled_boundaries,
    sampled_tip,
    simulate_loop,
    spectral_radius,
    tongue_tip,
)


def test_sampled_boundary_tends_to_continuous_as_dt_shrinks():
    a = [0.2, 0.3]
    cont = critical_wbar(a)
    errs = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        s = sampled_boundaries(a, dt=dt)
        errs.append(
            max(
                np.abs(s.wbar_low - cont.wbar_low).max(), np.abs(s.wbar_high - cont.wbar_high).max()
            )
        )
    assert errs[-1] < 2e-3
    # First order in dt: f''_n is the second difference centred at n - 1.
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(0.85 < o < 1.15 for o in orders), (errs, orders)


def _growth(p, n=10000, amp=1e-9, win=300):
    """Envelope growth per step of a direct simulation at tiny amplitude.

    The first half lets the faster-decaying modes die out; the growth is
    measured between two windows n/2 steps apart.
    """
    tr = simulate_loop(p, n, phi0_rad=amp)
    th = np.abs(tr.theta_rad)
    e1 = th[n // 2 - win : n // 2].max()
    e2 = th[n - win :].max()
    return math.log(e2 / e1) / (n // 2)


@pytest.mark.parametrize("delay", [0, 2])
def test_sampled_edges_against_direct_simulation(delay):
    b = sampled_boundaries([0.3], dt=0.035, delay_steps=delay)
    for edge, inward in ((b.wbar_low[0], +1), (b.wbar_high[0], -1)):
        for side, expect_growth in ((+1, True), (-1, False)):
            w = edge * (1 + side * inward * 3e-3)
            p = LoopParameters.from_abar(w, 0.3, delay_steps=delay)
            g = _growth(p)
            assert (g > 0) == expect_growth, (edge, w, g)
            assert g == pytest.approx(math.log(spectral_radius(p)), abs=5e-6)


def test_python_control_interconnection_matches_step_matrix():
    for delay, mode in ((0, "state"), (2, "state"), (1, "difference")):
        p = LoopParameters.from_abar(1.07, 0.27, delay_steps=delay, velocity=mode)
        dl = discrete_loop(p)
        poles = np.sort(np.abs(dl.poles))
        eig = np.sort(np.abs(np.linalg.eigvals(loop_matrix(p))))
        np.testing.assert_allclose(poles, eig, atol=1e-7)
        assert dl.closed.dt == pytest.approx(0.035)


def test_only_abar_matters_in_the_sampled_loop():
    r1 = spectral_radius(LoopParameters(wbar=0.9, a_v=0.5, a_r=0.08))
    r2 = spectral_radius(LoopParameters(wbar=0.9, a_v=0.2, a_r=0.2))
    assert r1 == pytest.approx(r2, rel=1e-9)


def test_delay_raises_the_tip():
    tips = [sampled_tip(delay_steps=d).abar for d in (0, 1, 2, 3)]
    assert all(tips[i] < tips[i + 1] for i in range(3))
    assert tips[0] > tongue_tip().abar  # above the continuous tip (eq. 6) too


def test_uncoupled_rest_state_decays_at_beta():
    # Truth: the free linear damped pendulum contracts by exp(-beta dt) a step.
    r = spectral_radius(LoopParameters.from_abar(1.0, 0.0))
    assert r == pytest.approx(math.exp(-0.45 * 0.035), rel=1e-6)


def test_difference_velocity_gives_a_different_tongue():
    tip = sampled_tip(velocity="difference")
    assert tip.wbar < 0.8 and tip.abar > 0.15
    b = sampled_boundaries([0.3], velocity="difference")
    assert b.wbar_high[0] < 0.9  # the tongue no longer contains wbar = 1


def test_state_shape_validation():
    p = LoopParameters.from_abar(1.0, 0.1, delay_steps=1)
    with pytest.raises(ValueError, match="shape"):
        simulate_loop(p, 10, state=initial_state(0.3))


def test_vectorised_edges_equal_the_scalar_search():
    """sampled_edges_many (Newton on det(M - e^{i theta} I), lanes) against sampled_boundaries."""
    from stability.sampled import sampled_edges_many

    a = np.array([0.08, 0.12, 0.2, 0.3, 0.4])
    betas = np.array([0.05, 0.3, 0.45, 0.8])
    frs = np.array([1.5, 1.57, 1.6, 1.55])
    e = sampled_edges_many(a, betas, frs, 0.035, delay_steps=1)
    for i in range(betas.size):
        ref = sampled_boundaries(a, betas[i], frs[i], 0.035, delay_steps=1)
        for got, want in ((e.wbar_low[i], ref.wbar_low), (e.wbar_high[i], ref.wbar_high)):
            assert np.array_equal(np.isfinite(got), np.isfinite(want))
            ok = np.isfinite(want)
            np.testing.assert_allclose(got[ok], want[ok], atol=1e-8)


def test_spectral_radius_many_matches_the_pointwise_eigenvalues():
    # independent truth: rho of loop_matrix point by point (numpy eigenvalues of the exact
    # Jacobian), at parameter sets off the nominal one, delays 0-2, beta_r apart from beta_v
    from stability import DampingModel, LoopParameters
    from stability.sampled import spectral_radius
    from stability.sampled_many import spectral_radius_many

    def params(w, a, f, d, b):
        return LoopParameters(
            wbar=w,
            a_v=a,
            a_r=a,
            beta_v_per_s=0.45,
            f_r_hz=f,
            dt_s=0.035,
            damping_r=DampingModel(b),
            delay_steps=d,
        )

    w = np.array([0.9, 1.0, 1.3, 0.7])
    a = np.array([0.25, 0.4, 0.3, 0.1])
    b = np.array([0.5, 0.6, 0.45, 0.3])
    f = np.array([1.5, 1.6, 1.57, 2.0])
    for d in (0, 1, 2):
        got = spectral_radius_many(w, a, 0.45, f, 0.035, delay_steps=d, beta_r=b)
        want = [spectral_radius(params(w[i], a[i], f[i], d, b[i])) for i in range(4)]
        np.testing.assert_allclose(got, want, rtol=1e-10)
    # broadcasting: (sets, points)
    g = spectral_radius_many(w[None, :], a[None, :], 0.45, f[:2, None], 0.035)
    assert g.shape == (2, 4)
    with pytest.raises(ValueError, match="f_r"):
        spectral_radius_many(w, a, 0.45, -1.0)


def test_the_polynomial_stability_test_agrees_with_the_eigenvalues():
    # independent truth: rho(M) > 1 from numpy's eigenvalues of the same Jacobians, against the
    # Schur-Cohn test of the Faddeev-LeVerrier characteristic polynomial; random lanes over the
    # range the identification's fits visit (abar 0.05-0.6, beta_r 0.05-1.5, f_r 1.4-1.75 Hz,
    # wbar 0.3-3), and lanes 1e-9 in wbar on either side of the edges (where rho is within
    # about 1e-10 of 1, the test's hardest case)
    from stability.sampled_many import _point_lanes, _rho_at, _unstable_at, sampled_edges_many

    rng = np.random.default_rng(7)
    n = 1500
    for d in (0, 1, 2):
        w, a = rng.uniform(0.3, 3.0, n), rng.uniform(0.05, 0.6, n)
        f, br = rng.uniform(1.4, 1.75, n), rng.uniform(0.05, 1.5, n)
        lanes = _point_lanes(w, a, 0.45, f, 0.035, d, "state", br)[:3]
        rho = _rho_at(*lanes)
        assert np.array_equal(_unstable_at(*lanes), rho > 1.0)
        assert 0.05 < np.mean(rho > 1.0) < 0.95  # both sides sampled
        rows = np.array([0.15, 0.25, 0.4])
        e = sampled_edges_many(rows, 0.45, f[:40], 0.035, delay_steps=d, beta_r=br[:40])
        edges = np.concatenate([e.wbar_low.ravel(), e.wbar_high.ravel()])
        ab = np.tile(np.repeat(rows[None, :], 40, axis=0).ravel(), 2)
        fb, bb = np.tile(np.repeat(f[:40], 3), 2), np.tile(np.repeat(br[:40], 3), 2)
        ok = np.isfinite(edges)
        for h in (-1e-9, 1e-9):
            lanes = _point_lanes(edges[ok] + h, ab[ok], 0.45, fb[ok], 0.035, d, "state", bb[ok])
            rho = _rho_at(*lanes[:3])
            clear = np.abs(rho - 1.0) > 1e-13  # the eigenvalues' own rounding apart
            assert clear.mean() > 0.9
            assert np.array_equal(_unstable_at(*lanes[:3])[clear], rho[clear] > 1.0)


def test_the_sampled_tip_is_searched_once_over_the_tongues_own_range(monkeypatch):
    import stability.sampled as sampled
    from stability import LoopParameters, TongueRequest, compute_tongue, spectral_radius

    calls = []
    real = sampled._tip

    def counted(*args, **kwargs):
        calls.append(args[1:])
        return real(*args, **kwargs)

    monkeypatch.setattr(sampled, "_tip", counted)
    kw = dict(dt=0.035, sigma_beta=0.1, sigma_f=0.01, n_samples_sampled=20)
    full = compute_tongue(TongueRequest(abar=[0.2], **kw))
    # rows asked for on 1.5 .. 2.5 only: the tongue's tip (near wbar 1) is outside it
    part = compute_tongue(TongueRequest(abar=[0.05, 0.15], wbar_min=1.5, wbar_max=2.5, **kw))
    assert len(calls) == 2  # one search per request, band and all
    assert part.tip == full.tip  # the tongue's tip, whatever range the rows asked for
    # the tip is on the boundary: rho(M) = 1 there (the loop's own linearisation)
    t = full.tip
    p = LoopParameters(wbar=t.wbar, a_v=t.abar, a_r=t.abar, dt_s=0.035)
    assert spectral_radius(p) == pytest.approx(1.0, abs=1e-6)
    assert spectral_radius(p.replace(a_v=t.abar * 0.98, a_r=t.abar * 0.98)) < 1
    # below the tip no edges; above it, a tongue outside the range asked for
    assert part.sampled.edge == ["below_tip", "beyond_range"]


def test_tip_scan_keeps_the_full_scans_minimum_bit_for_bit():
    # the tip's pruned scan (bisection to the end only where the minimum can be) against
    # the full vectorised bisection at every wbar: the same minimum, at the same wbar
    from stability.sampled import _critical_abar_grid, _critical_abar_scan_min, _Loop

    for beta, dt, delay in ((0.45, 0.035, 1), (0.494, 0.035, 0), (0.2, 0.1, 2)):
        loop = _Loop.of(beta, 1.57, dt, delay, "state")
        grid = np.linspace(0.3, 3.0, 136)
        full, fast = _critical_abar_grid(loop, grid), _critical_abar_scan_min(loop, grid)
        k = int(np.nanargmin(np.where(np.isfinite(full), full, np.nan)))
        assert int(np.nanargmin(np.where(np.isfinite(fast), fast, np.nan))) == k
        assert fast[k] == full[k]
        assert np.all((fast == full) | (fast == np.inf))
