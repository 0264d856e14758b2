"""The identification's cost parts: the sampled edges without a row-by-row reference, the
grid posterior of the design's exploration."""

from __future__ import annotations

import numpy as np

from stability import sampled_boundaries
from stability.sampled_many import sampled_edges_many


def test_edges_without_a_reference_equal_the_scalar_search_where_the_old_start_lost_them():
    # independent truth: the scalar bracketing search (sampled_boundaries) set by set. The
    # sets are ones where Newton from the continuous edges' middle and the continuous boundary
    # frequency lost an edge or settled on the other edge of the row (beta_v far from beta_r,
    # delays 1 and 2, abar up to 0.5): the row's inner point is now the lowest unstable of
    # five, theta the dominant multiplier's angle, and the root checked to be the nearest
    a = np.array([0.15, 0.25, 0.4, 0.5])
    cases = [  # (beta_v, f_r, beta_r, delay)
        (0.32, 1.498, 0.88, 2),
        (0.25, 1.515, 0.80, 1),
        (0.23, 1.610, 0.87, 1),
        (0.45, 1.600, 0.60, 2),
    ]
    for bv, f, br, d in cases:
        e = sampled_edges_many(a, bv, f, 0.035, delay_steps=d, beta_r=br)
        ref = sampled_boundaries(a, bv, f, 0.035, delay_steps=d, beta_r=br)
        for got, want in ((e.wbar_low[0], ref.wbar_low), (e.wbar_high[0], ref.wbar_high)):
            assert np.array_equal(np.isfinite(got), np.isfinite(want)), (bv, f, br, d, got, want)
            ok = np.isfinite(want)
            np.testing.assert_allclose(got[ok], want[ok], atol=1e-8)


def test_the_fallback_alone_finds_every_edge_of_the_scalar_search(monkeypatch):
    # Newton made to fail in every lane: each edge is then walked to and bisected in
    # batches (`_bracket_bisect`); against the scalar bracketing search set by set,
    # including the fifth bench truth's (beta 0.3, latency 2), whose second unstable band
    # above wbar 2.24 at abar 0.4 the walk must not reach past the tongue's own edge
    import stability.sampled_many as sm

    def fail(ps, om2, w, th, tol, maxit, ok):
        ok[:] = False

    monkeypatch.setattr(sm, "_newton_edges", fail)
    a = np.array([0.15, 0.25, 0.4, 0.5])
    for bv, f, br, d in ((0.45, 1.59, 0.30, 2), (0.32, 1.498, 0.88, 2), (0.45, 1.6, 0.6, 1)):
        e = sampled_edges_many(a, bv, f, 0.035, delay_steps=d, beta_r=br)
        ref = sampled_boundaries(a, bv, f, 0.035, delay_steps=d, beta_r=br)
        n = 0
        for got, want in ((e.wbar_low[0], ref.wbar_low), (e.wbar_high[0], ref.wbar_high)):
            assert np.array_equal(np.isfinite(got), np.isfinite(want)), (bv, f, br, d, got, want)
            ok = np.isfinite(want)
            np.testing.assert_allclose(got[ok], want[ok], atol=1e-9)
            n += ok.sum()
        assert e.n_fallback >= n  # every edge found came from the fallback


def test_grid_posterior_finds_the_set_whose_edges_made_the_sides():
    # noise-free sides made by the exact sampled edges of one grid set (f_r 1.6 Hz, beta
    # 0.45 1/s, delay 0): the posterior's mode is that set, and the run it asks for next is
    # one whose side the remaining sets disagree on (between them, not far outside)
    from ident.tongue_grid import GridPosterior

    rows = np.array([0.25, 0.4])
    g = GridPosterior(rows, 0.45, 1.57, 0.035, 0, 0.05, n_f=41, n_beta=5, width=0.004)
    k = int(np.argmin(np.abs(g.f - 1.6) + np.abs(g.b - 0.45)))
    f_true, b_true = g.f[k], g.b[k]
    e = sampled_edges_many(rows, 0.45, f_true, 0.035, beta_r=b_true)
    lo, hi = e.wbar_low[0] * f_true / 1.57, e.wbar_high[0] * f_true / 1.57
    w, ab, side = [], [], []
    for j, a in enumerate(rows):
        for x in np.arange(lo[j] - 0.1, hi[j] + 0.1, 0.01):
            w.append(x)
            ab.append(a)
            side.append(lo[j] < x < hi[j])
    g.update(w, ab, side)
    d, f, b = g.best()
    assert (d, f, b) == (0, f_true, b_true)
    m, s = g.f_r_summary()
    step = float(np.diff(np.unique(g.f))[0])  # the grid's f_r step
    assert abs(m - f_true) < 2 * step and s < 0.004 * m
    c = g.choose(np.array([lo[0] - 0.2, lo[0], hi[1] + 0.2]), np.array([0.25, 0.25, 0.4]))
    assert c["wbar"] == lo[0] and c["gain"] > 0
