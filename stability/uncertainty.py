"""Uncertainty of the critical boundaries from uncertain beta and f_r.

Linear propagation uses analytic sensitivities of the closed form: on the
boundary abar^2 = abar_c^2(wbar; beta, omega_0), so by implicit
differentiation

.. math:: \\frac{\\partial\\bar\\omega_c}{\\partial\\beta} =
          -\\frac{\\partial_\\beta \\bar a_c^2}{\\partial_{\\bar\\omega}\\bar a_c^2},\\qquad
          \\frac{\\partial\\bar\\omega_c}{\\partial f_r} =
          -2\\pi\\frac{\\partial_{\\omega_0}\\bar a_c^2}{\\partial_{\\bar\\omega}\\bar a_c^2},

and sigma_w^2 = (d w/d beta sigma_beta)^2 + (d w/d f sigma_f)^2 (beta and f_r
independent). The derivatives of abar_c^2 are sympy derivatives of
`Derivation.abar_c2_equal`, their generated code cached (no sympy once
cached: `stability._derived_cache`). Near the tip d abar_c^2 / d wbar -> 0
and the linear band diverges while the true spread stays finite; `boundary_band`
checks the propagation against Monte-Carlo samples (beta drawn from a normal
truncated to beta > 0) of the same tongue (the sampled-data one, with its
delay, when the band belongs to it: `stability.sampled_many.sampled_edges_many`)
and flags the rows where the two disagree; the [16th, 84th] percentiles of
those samples are the band where the linear one is not valid.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np

from ._derived_cache import derived_functions
from .limits import check_memory
from .paper import PAPER, check_nonnegative, check_positive
from .tongue import TongueBoundary, closed_form_edges, critical_wbar

__all__ = ["BoundaryBand", "boundary_sensitivities", "boundary_band", "Sensitivities"]


@functools.lru_cache(maxsize=1)
def _derivs():
    """d abar_c^2 / d wbar, d beta, d omega_0 (equal damping), from the derivation's cache.

    The generated code is kept by `stability._derived_cache` (sympy derives and
    lambdifies it once per change of the derivation), so that the band needs no sympy.
    """
    f = derived_functions("uncertainty", [__file__], _sensitivity_expressions)
    return f["d_wbar"], f["d_beta"], f["d_omega_0"]


def _sensitivity_expressions() -> dict:
    """{name: (argument symbols, expression)} of the derivatives of abar_c^2 (imports sympy)."""
    import sympy as sp

    from .symbolic import SYMBOLS, derive

    ac2 = derive().abar_c2_equal
    w, b, w0 = SYMBOLS["wbar"], SYMBOLS["beta"], SYMBOLS["omega_0"]
    args = (w, b, w0)
    return {
        "d_wbar": (args, sp.diff(ac2, w)),
        "d_beta": (args, sp.diff(ac2, b)),
        "d_omega_0": (args, sp.diff(ac2, w0)),
    }


def check_samples(n) -> int:
    """``n`` as the number of Monte-Carlo samples: a whole number >= 2, else `ValueError`."""
    ok = not isinstance(n, bool) and isinstance(n, (int, float, np.integer, np.floating))
    if not (ok and math.isfinite(n) and n == int(n) and n >= 2):
        raise ValueError(f"n-samples: expected a whole number >= 2, found {n!r}")
    return int(n)


@dataclass(frozen=True)
class Sensitivities:
    """d wbar_c / d beta [s] and d wbar_c / d f_r [1/Hz] along given edges.

    Attributes
    ----------
    wbar : ndarray
        The edge positions.
    d_beta : ndarray
        Sensitivity to beta [s].
    d_f : ndarray
        Sensitivity to f_r [s] (per Hz).
    """

    wbar: np.ndarray
    d_beta: np.ndarray
    d_f: np.ndarray


def boundary_sensitivities(wbar_edges, beta=PAPER.beta_per_s, f_r=PAPER.f_r_hz) -> Sensitivities:
    """Analytic sensitivities of an edge wbar_c to beta and f_r (equal damping).

    Parameters
    ----------
    wbar_edges : array_like
        Edge positions (NaN allowed; gives NaN).
    beta, f_r : float
        [1/s], [Hz].

    Returns
    -------
    Sensitivities
    """
    dw, db, dw0 = _derivs()
    w = np.asarray(wbar_edges, dtype=float)
    w0 = 2 * math.pi * f_r
    gw = dw(w, beta, w0)
    with np.errstate(divide="ignore", invalid="ignore"):
        sb = -db(w, beta, w0) / gw
        sf = -2 * math.pi * dw0(w, beta, w0) / gw
    return Sensitivities(w, sb * np.ones_like(w), sf * np.ones_like(w))


@dataclass(frozen=True)
class BoundaryBand:
    """Edges with their standard uncertainties.

    Attributes
    ----------
    boundary : TongueBoundary
        The nominal edges.
    wbar_low_sigma, wbar_high_sigma : ndarray, shape (m,)
        Linearly propagated standard uncertainties (NaN where no edge).
    wbar_low_sigma_sampled, wbar_high_sigma_sampled : ndarray, shape (m,)
        Standard deviation of the edges over the samples (NaN where fewer
        than half the samples have an edge).
    no_edge_fraction : ndarray, shape (m,)
        Fraction of samples whose tongue tip lies above abar.
    linear_valid : ndarray of bool, shape (m,)
        True where the linear and sampled sigmas agree to 20 % and every
        sample has an edge.
    valid_above_abar : float
        The smallest abar of the request above which every row is valid
        (NaN if none).
    n_samples : int
    seed : int
    wbar_low_band, wbar_high_band : ndarray, shape (m, 2)
        The [16th, 84th] percentiles of the Monte-Carlo edges (NaN where
        fewer than half the samples have an edge): the band drawn where the
        linear propagation is not valid.
    monte_carlo : str
        Which tongue the samples were drawn from: "continuous" or "sampled".
    """

    boundary: TongueBoundary
    wbar_low_sigma: np.ndarray
    wbar_high_sigma: np.ndarray
    wbar_low_sigma_sampled: np.ndarray
    wbar_high_sigma_sampled: np.ndarray
    no_edge_fraction: np.ndarray
    linear_valid: np.ndarray
    valid_above_abar: float
    n_samples: int
    seed: int
    wbar_low_band: np.ndarray | None = None
    wbar_high_band: np.ndarray | None = None
    monte_carlo: str = "continuous"


def boundary_band(
    abar,
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    sigma_beta=PAPER.sigma_beta_per_s,
    sigma_f=PAPER.sigma_f_hz,
    *,
    boundary: TongueBoundary | None = None,
    sensitivities=None,
    wbar_min=0.3,
    wbar_max=3.0,
    n_samples=4000,
    seed=0,
    sampled: dict | None = None,
) -> BoundaryBand:
    """Band of critical boundaries for uncertain beta and f_r.

    Parameters
    ----------
    abar : array_like, shape (m,)
    beta, f_r : float
        Nominal values [1/s], [Hz].
    sigma_beta, sigma_f : float
        Standard uncertainties [1/s], [Hz], >= 0.
    boundary : TongueBoundary, optional
        Nominal edges to attach the band to (default: the continuous ones).
    sensitivities : callable, optional
        ``f(boundary) -> (low Sensitivities, high Sensitivities)`` to use
        instead of the analytic continuous ones (the sampled tongue passes
        finite differences of its own edges).
    n_samples : int
        Monte-Carlo samples for the check (beta truncated to > 0).
    seed : int
        Seed of `numpy.random.default_rng`.
    sampled : dict, optional
        ``{"dt": s, "delay_steps": d, "velocity": v}``: the Monte-Carlo samples
        the sampled-data tongue (with its delay) through
        `stability.sampled_many.sampled_edges_many`, the same tongue as ``boundary``;
        default: the continuous closed form.

    Returns
    -------
    BoundaryBand
    """
    sb = check_nonnegative("sigma-beta", sigma_beta)
    sf = check_nonnegative("sigma-fr", sigma_f)
    check_positive("fr", f_r)
    a = np.atleast_1d(np.asarray(abar, dtype=float))
    n_samples = check_samples(n_samples)
    # the draws, their edges per row and the percentiles' copies: about 16 float64 a pair
    check_memory(
        "n-samples",
        8.0 * n_samples * (8 + 8 * a.size),
        f"a Monte Carlo of {n_samples} samples over {a.size} rows",
    )
    if boundary is None:
        boundary = critical_wbar(a, beta, f_r, wbar_min=wbar_min, wbar_max=wbar_max)
    if sensitivities is None:
        lo_s = boundary_sensitivities(boundary.wbar_low, beta, f_r)
        hi_s = boundary_sensitivities(boundary.wbar_high, beta, f_r)
    else:
        lo_s, hi_s = sensitivities(boundary)
    sig_lo = np.hypot(lo_s.d_beta * sb, lo_s.d_f * sf)
    sig_hi = np.hypot(hi_s.d_beta * sb, hi_s.d_f * sf)
    rng = np.random.default_rng(seed)
    betas = np.empty(0)
    while betas.size < n_samples:
        draw = rng.normal(beta, sb, size=2 * n_samples) if sb > 0 else np.full(n_samples, beta)
        betas = np.concatenate([betas, draw[draw > 0]])
    betas = betas[:n_samples]
    fs = rng.normal(f_r, sf, size=n_samples) if sf > 0 else np.full(n_samples, f_r)
    fs = np.clip(fs, 1e-9, None)
    w0s = 2 * math.pi * fs[:, None]
    if sampled is None:
        lows, highs, _below, unb = closed_form_edges(
            a[None, :], betas[:, None], betas[:, None], w0s
        )
        highs = np.where(unb, np.nan, highs)
        kind = "continuous"
    else:
        from .sampled_many import sampled_edges_many

        e = sampled_edges_many(
            a,
            betas,
            fs,
            sampled["dt"],
            delay_steps=sampled.get("delay_steps", 0),
            velocity=sampled.get("velocity", "state"),
            reference=boundary,
            wbar_min=wbar_min,
            wbar_max=wbar_max,
        )
        lows, highs = e.wbar_low, e.wbar_high
        kind = "sampled"
    none = np.mean(~np.isfinite(lows), axis=0)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mc_lo = np.where(
            none < 0.5, np.nanstd(np.where(np.isfinite(lows), lows, np.nan), axis=0), np.nan
        )
        mc_hi = np.where(
            np.mean(~np.isfinite(highs), axis=0) < 0.5,
            np.nanstd(np.where(np.isfinite(highs), highs, np.nan), axis=0),
            np.nan,
        )

    def pct(x):
        ok = np.mean(np.isfinite(x), axis=0) >= 0.5
        out = np.full((a.size, 2), np.nan)
        if ok.any():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                out[ok] = np.nanpercentile(x[:, ok], [16, 84], axis=0).T
        return out

    band_lo, band_hi = pct(lows), pct(highs)

    def agree(lin, mc):
        return (
            np.isfinite(lin) & np.isfinite(mc) & (np.abs(lin - mc) <= 0.2 * np.maximum(mc, 1e-15))
        )

    valid = (none == 0) & agree(sig_lo, mc_lo) & agree(sig_hi, mc_hi)
    valid_above = math.nan
    if valid.any():
        # the smallest abar such that all larger requested abar are valid
        order = np.argsort(a)
        ok = valid[order]
        if ok[-1]:
            k = len(ok) - 1
            while k > 0 and ok[k - 1]:
                k -= 1
            valid_above = float(a[order][k])
    return BoundaryBand(
        boundary,
        sig_lo,
        sig_hi,
        mc_lo,
        mc_hi,
        none,
        valid,
        valid_above,
        int(n_samples),
        int(seed),
        band_lo,
        band_hi,
        kind,
    )
