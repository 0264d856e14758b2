"""Calibration of beta and f_r from free decays: the job behind ``interreality calibrate``.

For each recording: read (`ident.io`), split into free-decay events and
prepare each (`ident.prepare`), first guesses (`ident.methods`), then the
filterpy estimator (`ident.ukf`) for each damping model asked. With
``damping="auto"`` the three models (linear, linear + quadratic, linear +
Coulomb) are compared by the Bayesian information criterion of the filter's
innovations, BIC = -2 ln L + k ln n, and by the whiteness of the residuals
(Ljung-Box); an extra term is kept only when it lowers the BIC by more than
10. The measurement noise starts from the encoder resolution (q^2 / 12) or
the noise of the second differences, and is re-estimated from the residuals
when the model misses by more than that.

Uncertainty, in two parts kept apart (``_stat`` and ``_sys``; the totals
``beta_sigma``, ``f_r_sigma`` add them in quadrature):

* statistical: the filter's final covariance, inflated by
  sqrt((1 + r1) / (1 - r1)) when the residuals are positively correlated at
  lag 1 (r1), so that correlated misfit is not counted as independent
  information;
* systematic, what the data say about the model: (i) the damping models by
  their evidence, weights w_m proportional to exp(-Delta BIC_m / (2 s^2))
  with s the same inflation (correlated residuals overstate the evidence),
  and the weighted spread sqrt(sum_m w_m (x_m - x_chosen)^2) of each
  quantity about the chosen model's value; for the damping (beta and the
  equivalent beta), when even the chosen model's residuals are not white
  (Ljung-Box p < 0.01) the data reject every damping law and cannot tell
  them apart, and the physical models weigh equally; (ii) the window: the chosen
  model fitted to the first and to the second half of the decay, and the
  part of their difference d beyond its statistical expectation,
  sqrt(max(0, d^2 - s1^2 - s2^2)) / 2 (an excess-variance estimate).

The equivalent linear damping at a stated amplitude
(`stability.equivalent_linear_beta`, default 0.3 rad) is given beside the
chosen model, with the same two parts.

Cross-checks, reported beside: the paper's exponential fit to the peaks, the
logarithmic decrement (both assume linear damping), and a least-squares fit
of the ODE's solution started from the filter's answer with the chosen model;
a disagreement of the least-squares fit beyond 3 total standard
uncertainties is a warning.

Several decays (files, MAT segments, groups, events in one file) give
per-decay results and a combined estimate (inverse-variance weighted mean,
weights from the totals); its statistical part is that of the mean, its
systematic part the weighted mean of the decays' systematic parts (taken as
common) and the excess scatter (Birge ratio above 1). Pairwise pulls between
the decays are reported.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

from stability import (
    AMPLITUDE_OF_INTEREST_RAD,
    CALIBRATION_SCHEMA,
    CALIBRATION_SCHEMA_VERSION,
    DampingModel,
    ResultDisplay,
    equivalent_linear_beta,
    sha256_file,
)

from .io import ReadOptions, Recording, RecordingError, check_plausible, read_recording
from .methods import (
    Estimate,
    frequency_guess,
    log_decrement,
    ode_least_squares,
    peak_exponential,
)
from .prepare import DecayEvent, PreparedDecay, prepare_decay, split_events
from .ukf import DAMPING_MODELS, UKFFit, ukf_fit

__all__ = [
    "FitResult",
    "CalibrationResult",
    "calibrate_recording",
    "calibrate",
    "ljung_box",
    "choose_model",
]

BIC_MARGIN = 10.0
WHITE_P = 0.01
"""Residuals with a Ljung-Box p below this are not white (the model misses)."""
CONSEQUENCE, INFO = "consequence", "info"


def ljung_box(res: np.ndarray, lags: int = 10) -> float:
    """p-value of the Ljung-Box test of whiteness of residuals."""
    x = np.asarray(res, float) - np.mean(res)
    n = x.size
    lags = max(1, min(lags, n // 5))
    c0 = float(x @ x)
    q = 0.0
    for k in range(1, lags + 1):
        rk = float(x[:-k] @ x[k:]) / c0
        q += rk * rk / (n - k)
    q *= n * (n + 2)
    return float(stats.chi2.sf(q, lags))


def _lag1(res) -> float:
    x = np.asarray(res, float) - np.mean(res)
    return float(x[:-1] @ x[1:] / (x @ x))


def _warn(kind: str, rank: str, text: str) -> dict:
    return {"kind": kind, "rank": rank, "text": text}


@dataclass(frozen=True)
class FitResult:
    """Calibration of one free decay.

    Attributes
    ----------
    source : str
    beta, beta_sigma, f_r, f_r_sigma : float
        [1/s], [Hz]; the sigmas are totals (statistical and systematic).
    beta_sigma_stat, beta_sigma_sys, f_r_sigma_stat, f_r_sigma_sys : float
        The two parts [1/s], [Hz].
    systematics : dict
        Per quantity (beta, f_r, beta_eq): the model and window terms.
    cov : ndarray, shape (2, 2)
        Covariance of (beta, f_r), statistical, scaled to the totals.
    damping_model : str
    coefficients : dict
        beta_per_s, quadratic_per_rad, coulomb_rad_per_s2 with their sigmas.
    equivalent : dict
        `stability.EquivalentDamping.to_dict` at the stated amplitude, with
        ``beta_sigma``, ``beta_sigma_stat``, ``beta_sigma_sys`` [1/s].
    offset_rad : float
        Equilibrium angle in the recording's zero [rad].
    residual_rms_rad : float
    noise_rad : float
        Measurement noise used [rad].
    inflation : float
        Factor applied to the filter's uncertainties (residual correlation).
    samples : int
        Samples fitted.
    models : dict
        Per model: log_likelihood, bic, ljung_box_p, beta, f_r, evidence weight.
    beta_model_spread : float
        Largest difference of beta between the models fitted [1/s].
    cross_checks : list of dict
    warnings : list of dict
        kind, rank ("consequence" or "info"), text; consequences first.
    event : dict or None
        The event of the recording this decay is (`DecayEvent.to_dict`).
    reading : dict
        What the reader did (`Recording.metadata`).
    prep : PreparedDecay
    fit : UKFFit
    """

    source: str
    beta: float
    beta_sigma: float
    f_r: float
    f_r_sigma: float
    beta_sigma_stat: float
    beta_sigma_sys: float
    f_r_sigma_stat: float
    f_r_sigma_sys: float
    systematics: dict
    cov: np.ndarray
    damping_model: str
    coefficients: dict
    equivalent: dict
    offset_rad: float
    residual_rms_rad: float
    noise_rad: float
    inflation: float
    samples: int
    models: dict
    beta_model_spread: float
    cross_checks: list
    warning_details: list
    event: dict | None
    reading: dict
    prep: PreparedDecay = field(repr=False)
    fit: UKFFit = field(repr=False)

    @property
    def warnings(self) -> list[str]:
        """The warnings' texts, consequences first."""
        return [w["text"] for w in self.warning_details]

    def to_dict(self) -> dict:
        """The per-decay part of the calibration schema."""
        return {
            "source": self.source,
            "beta": self.beta,
            "beta_sigma": self.beta_sigma,
            "beta_sigma_stat": self.beta_sigma_stat,
            "beta_sigma_sys": self.beta_sigma_sys,
            "f_r": self.f_r,
            "f_r_sigma": self.f_r_sigma,
            "f_r_sigma_stat": self.f_r_sigma_stat,
            "f_r_sigma_sys": self.f_r_sigma_sys,
            "systematics": self.systematics,
            "cov": self.cov.tolist(),
            "damping_model": self.damping_model,
            "damping_coefficients": self.coefficients,
            "equivalent_linear_damping": self.equivalent,
            "offset_rad": self.offset_rad,
            "residual_rms_rad": self.residual_rms_rad,
            "noise_rad": self.noise_rad,
            "uncertainty_inflation": self.inflation,
            "samples": self.samples,
            "release_s": self.prep.t0_s,
            "fit_end_s": self.prep.t0_s + float(self.prep.t_s[-1]),
            "decimation": self.prep.decimation,
            "cycles": self.prep.n_cycles,
            "event": self.event,
            "reading": _reading_dict(self.reading),
            "models": self.models,
            "beta_model_spread": self.beta_model_spread,
            "cross_checks": self.cross_checks,
            "warnings": self.warnings,
            "warning_details": self.warning_details,
        }


def _reading_dict(meta: dict) -> dict:
    keep = (
        "format",
        "time_column",
        "angle_column",
        "sigma_column",
        "group_column",
        "group",
        "header",
        "angle_unit",
        "angle_scale",
        "seconds_per_time_unit",
        "time_source",
        "window_s",
        "partial_last_line_dropped",
        "unwrapped_jumps",
        "packet_shifts_turns",
        "n_gaps",
        "gaps",
        "variable",
        "time_variable",
        "row",
        "segment",
        "sidecar",
        "notes",
    )
    return {k: meta[k] for k in keep if k in meta}


def _guess(prep: PreparedDecay) -> dict:
    ld = log_decrement(prep)
    beta = max(ld.beta if ld.beta and ld.beta > 0 else 0.1, 1e-3)
    w0 = frequency_guess(prep, beta)
    return {
        "theta0": float(prep.theta_rad[0] - prep.offset_rad),
        "omega_dot0": 0.0,
        "beta": beta,
        "omega0": w0,
        "offset": prep.offset_rad,
        "c": 0.0,
    }


def _fit_model(prep, guess, model, noise):
    """Fit, then re-fit once with the noise re-estimated from the residuals.

    The residual variance of the first fit (floored at q^2 / 12, the
    encoder's own) replaces the first guess when the two differ by more than
    20 %: at low sample rates the second differences the first guess comes
    from are dominated by the motion, at high rates by correlated
    quantisation.
    """
    fit = ukf_fit(
        prep.t_s, prep.theta_rad, guess, model=model, noise_rad=noise, sigma_rad=prep.sigma_rad
    )
    rms = float(np.sqrt(np.mean(fit.residuals**2)))
    q = (prep.resolution_rad or 0.0) / math.sqrt(12.0) / math.sqrt(prep.decimation)
    new = max(rms, q, 1e-9)
    if abs(new - noise) > 0.2 * noise:
        noise = new
        fit = ukf_fit(
            prep.t_s, prep.theta_rad, guess, model=model, noise_rad=noise, sigma_rad=prep.sigma_rad
        )
    return fit, noise


def _quantities(fit: UKFFit, infl: float, amplitude: float) -> dict:
    """beta [1/s], f_r [Hz] and beta_eq(A) [1/s] of one fit, each (value, stat sigma)."""
    p, cov = fit.params, fit.cov * infl**2
    beta, w0 = float(p[0]), float(p[1])
    out = {
        "beta": (beta, math.sqrt(max(cov[0, 0], 0.0))),
        "f_r": (w0 / (2 * math.pi), math.sqrt(max(cov[1, 1], 0.0)) / (2 * math.pi)),
    }
    c = float(p[3]) if p.size > 3 else 0.0
    dm = DampingModel(
        max(beta, 0.0),
        max(c, 0.0) if fit.model == "quadratic" else 0.0,
        max(c, 0.0) if fit.model == "coulomb" else 0.0,
    )
    eq = equivalent_linear_beta(dm, amplitude, max(w0, 1e-9))
    # beta_eq is linear in (beta, c): its gradient is (1, beta_eq per unit c)
    var = cov[0, 0]
    if fit.model in ("quadratic", "coulomb"):
        unit = (
            DampingModel(0.0, 1.0, 0.0) if fit.model == "quadratic" else DampingModel(0.0, 0.0, 1.0)
        )
        u = equivalent_linear_beta(unit, amplitude, max(w0, 1e-9))
        k = u.quadratic_per_s + u.coulomb_per_s
        var = cov[0, 0] + 2 * k * cov[0, 3] + k * k * cov[3, 3]
    out["beta_eq"] = (eq.beta_per_s, math.sqrt(max(float(var), 0.0)))
    out["_equivalent"] = eq
    return out


def _window_fits(prep, fit, model, noise, infl, amplitude):
    """The chosen model fitted to the first and the second half of the decay."""
    t, y = prep.t_s, prep.theta_rad
    k = prep.peak_t_s.size // 2
    if k < 4 or prep.peak_t_s.size - k < 5:
        return None
    t_mid = float(prep.peak_t_s[k])
    i_mid = int(np.searchsorted(t, t_mid))
    off = float(fit.params[2])
    base = {
        "beta": float(fit.params[0]),
        "omega0": float(fit.params[1]),
        "offset": off,
        "c": float(fit.params[3]) if fit.params.size > 3 else 0.0,
    }
    halves = []
    for a, b in ((0, i_mid + 1), (i_mid, t.size)):
        if b - a < 20:
            return None
        g = dict(base, theta0=float(y[a] - off), omega_dot0=0.0)
        if a == 0:
            g["theta0"], g["omega_dot0"] = float(fit.x0[0]), float(fit.x0[1])
        tt = t[a:b] - t[a]
        sig = None if prep.sigma_rad is None else prep.sigma_rad[a:b]
        try:
            f = ukf_fit(tt, y[a:b], g, model=model, noise_rad=noise, sigma_rad=sig)
        except (np.linalg.LinAlgError, ValueError):
            return None
        halves.append(_quantities(f, infl, amplitude))
    return halves


def _local_fit(prep, fit, model, noise, infl, amplitude):
    """The chosen model fitted to the swings within a factor sqrt(2) of the amplitude.

    Over a narrow range of amplitude every damping law looks alike, so the
    equivalent beta there hardly depends on the law; None when fewer than
    three cycles lie in the range.
    """
    a = prep.peak_amp_rad
    inside = np.flatnonzero((a >= amplitude / math.sqrt(2)) & (a <= amplitude * math.sqrt(2)))
    if inside.size < 7:
        return None
    k0, k1 = int(inside[0]), int(inside[-1])
    t, y = prep.t_s, prep.theta_rad
    i0 = int(np.searchsorted(t, prep.peak_t_s[k0]))
    i1 = int(np.searchsorted(t, prep.peak_t_s[k1])) + 1
    if i1 - i0 < 20:
        return None
    off = float(fit.params[2])
    g = {
        "beta": float(fit.params[0]),
        "omega0": float(fit.params[1]),
        "offset": off,
        "c": float(fit.params[3]) if fit.params.size > 3 else 0.0,
        "theta0": float(y[i0] - off),
        "omega_dot0": 0.0,
    }
    sig = None if prep.sigma_rad is None else prep.sigma_rad[i0:i1]
    try:
        f = ukf_fit(t[i0:i1] - t[i0], y[i0:i1], g, model=model, noise_rad=noise, sigma_rad=sig)
    except (np.linalg.LinAlgError, ValueError):
        return None
    return _quantities(f, infl, amplitude)


def _systematics(table_q, weights, weights_damping, chosen, halves, local=None):
    """Model, window and local terms per quantity, and the totals' systematic parts."""
    out = {}
    for name in ("beta", "f_r", "beta_eq"):
        w_of = weights if name == "f_r" else weights_damping
        x0 = table_q[chosen][name][0]
        model_t = math.sqrt(sum(w * (table_q[m][name][0] - x0) ** 2 for m, w in w_of.items()))
        win_t, diff = 0.0, None
        if halves is not None:
            (a, sa), (b, sb) = halves[0][name], halves[1][name]
            diff = a - b
            win_t = 0.5 * math.sqrt(max(0.0, diff * diff - sa * sa - sb * sb))
        loc_t, loc_v = 0.0, None
        if local is not None and name == "beta_eq":
            # nested fits (Hausman): the difference's variance is s_local^2 - s_full^2
            loc_v, sl = local[name]
            s0 = table_q[chosen][name][1]
            dd = loc_v - x0
            loc_t = math.sqrt(max(0.0, dd * dd - max(sl * sl - s0 * s0, 0.0)))
        out[name] = {
            "model": model_t,
            "window": win_t,
            "local": loc_t,
            "local_value": loc_v,
            "window_halves": None if halves is None else [halves[0][name][0], halves[1][name][0]],
            "window_difference_sigma": None
            if halves is None
            else math.hypot(halves[0][name][1], halves[1][name][1]),
            "sys": math.sqrt(model_t**2 + win_t**2 + loc_t**2),
        }
    return out


def choose_model(models: list[str]) -> str:
    """The damping model chosen most often; a tie goes to the simpler model.

    Deterministic (the order of `ident.DAMPING_MODELS`: linear, quadratic,
    coulomb), whatever the hash seed.
    """
    if not models:
        raise ValueError("models: expected at least one damping model, found none")
    known = [m for m in DAMPING_MODELS if m in models]
    return max(known, key=lambda m: (models.count(m), -DAMPING_MODELS.index(m)))


def calibrate_recording(
    rec: Recording,
    damping: str = "auto",
    *,
    event: DecayEvent | None = None,
    freq_hz: float | None = None,
    at_amplitude_rad: float = AMPLITUDE_OF_INTEREST_RAD,
) -> FitResult:
    """Calibrate one free decay (a recording, or one event of it).

    Parameters
    ----------
    rec : Recording
    damping : {"auto", "linear", "quadratic", "coulomb"}
    event : DecayEvent, optional
        The event of ``rec`` to fit (default: its longest, `split_events`).
    freq_hz : float, optional
        The recording's dominant frequency [Hz], if known.
    at_amplitude_rad : float
        Amplitude at which the equivalent linear damping is stated [rad].

    Returns
    -------
    FitResult
    """
    if damping != "auto" and damping not in DAMPING_MODELS:
        raise ValueError(f"damping: expected auto, {', '.join(DAMPING_MODELS)}, found {damping!r}")
    prep = prepare_decay(rec, event=event, freq_hz=freq_hz)
    guess = _guess(prep)
    models = DAMPING_MODELS if damping == "auto" else (damping,)
    n = prep.t_s.size
    # The reference noise: the linear model's (re-estimated from its residuals).
    # Every model is scored at that one noise level, so that the likelihoods compare.
    ref_fit, ref_noise = _fit_model(
        prep, guess, "linear" if "linear" in models else models[0], prep.noise_rad
    )
    scored, failed = {}, {}
    for m in models:
        if m == ref_fit.model:
            scored[m] = ref_fit
            continue
        try:
            scored[m] = ukf_fit(
                prep.t_s,
                prep.theta_rad,
                guess,
                model=m,
                noise_rad=ref_noise,
                sigma_rad=prep.sigma_rad,
            )
        except (ValueError, np.linalg.LinAlgError) as exc:
            # the filter diverged for this model: it is not a candidate
            failed[m] = f"the filter diverged ({str(exc)[:80]})"
    table = {}
    for m, fit in scored.items():
        ll = fit.log_likelihood
        c = float(fit.params[3]) if fit.params.size > 3 else None
        c_sig = float(np.sqrt(fit.cov[3, 3])) if c is not None else None
        table[m] = {
            "log_likelihood": ll,
            "bic": -2 * ll + fit.n_params * math.log(n),
            "ljung_box_p": ljung_box(fit.residuals),
            "beta": float(fit.params[0]),
            "f_r": float(fit.params[1] / (2 * math.pi)),
            "coefficient": c,
            "coefficient_sigma": c_sig,
            # an extra friction term must come out positive to be physical
            "physical": c is None or c > -2 * c_sig,
        }
    chosen = ref_fit.model
    best = table[chosen]["bic"]
    for m in scored:
        if m != chosen and table[m]["physical"] and table[m]["bic"] < best - BIC_MARGIN:
            chosen, best = m, table[m]["bic"]
    if chosen == ref_fit.model:
        fits = {chosen: (ref_fit, ref_noise)}
    else:
        try:
            fits = {chosen: _fit_model(prep, guess, chosen, ref_noise)}
        except (ValueError, np.linalg.LinAlgError):
            fits = {chosen: (scored[chosen], ref_noise)}
        if float(fits[chosen][0].params[3]) < 0:  # unphysical after the final fit
            chosen = ref_fit.model
            fits = {chosen: (ref_fit, ref_noise)}
    fit, noise = fits[chosen]
    scored[chosen] = fit
    r1 = _lag1(fit.residuals)
    infl = math.sqrt((1 + r1) / (1 - r1)) if 0 < r1 < 0.999 else 1.0
    amp = float(at_amplitude_rad)
    # evidence weights over the physical models, the BIC deflated by the inflation;
    # when even the chosen model's residuals are not white, the data reject every
    # model and cannot tell them apart: equal weights (the spread between them)
    phys = [m for m in table if table[m]["physical"]]
    bics = np.array([table[m]["bic"] for m in phys]) / infl**2
    w = np.exp(-0.5 * (bics - bics.min()))
    weights = {m: float(v) for m, v in zip(phys, w / w.sum(), strict=True)}
    weights_damping = dict(weights)
    for m in table:
        table[m]["evidence_weight"] = weights.get(m, 0.0)
    for m, why in failed.items():
        table[m] = {
            "failed": why,
            "physical": False,
            "evidence_weight": 0.0,
            "bic": None,
            "beta": None,
            "f_r": None,
        }
    table_q = {m: _quantities(scored[m], infl, amp) for m in scored}
    halves = _window_fits(prep, fit, chosen, noise, infl, amp)
    local = _local_fit(prep, fit, chosen, noise, infl, amp)
    if local is None and table[chosen]["ljung_box_p"] < WHITE_P:
        # no swings near the amplitude of interest and the residuals say every
        # damping law misses: the data cannot tell the laws apart there
        weights_damping = {m: 1.0 / len(phys) for m in phys}
    systematics = _systematics(table_q, weights, weights_damping, chosen, halves, local)
    q = table_q[chosen]
    beta, bs_stat = q["beta"]
    f_r, fs_stat = q["f_r"]
    bs_sys, fs_sys = systematics["beta"]["sys"], systematics["f_r"]["sys"]
    bs, fs = math.hypot(bs_stat, bs_sys), math.hypot(fs_stat, fs_sys)
    cov_p = fit.cov * infl**2
    j = np.diag([1.0, 1.0 / (2 * math.pi)])
    cov = j @ cov_p[:2, :2] @ j
    # the statistical correlation, scaled to the totals
    rho = cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1]) if cov[0, 0] > 0 and cov[1, 1] > 0 else 0
    cov = np.array([[bs * bs, rho * bs * fs], [rho * bs * fs, fs * fs]])
    coeffs = {
        "beta_per_s": beta,
        "beta_per_s_sigma": bs,
        "quadratic_per_rad": 0.0,
        "quadratic_per_rad_sigma": None,
        "coulomb_rad_per_s2": 0.0,
        "coulomb_rad_per_s2_sigma": None,
    }
    if chosen == "quadratic":
        coeffs["quadratic_per_rad"] = float(fit.params[3])
        coeffs["quadratic_per_rad_sigma"] = float(math.sqrt(cov_p[3, 3]))
    if chosen == "coulomb":
        coeffs["coulomb_rad_per_s2"] = float(fit.params[3])
        coeffs["coulomb_rad_per_s2_sigma"] = float(math.sqrt(cov_p[3, 3]))
    eq = q["_equivalent"].to_dict()
    eq_stat, eq_sys = q["beta_eq"][1], systematics["beta_eq"]["sys"]
    eq.update(
        beta_sigma=math.hypot(eq_stat, eq_sys), beta_sigma_stat=eq_stat, beta_sigma_sys=eq_sys
    )
    warns = [_warn("reading", INFO, note) for note in rec.metadata.get("notes", [])] + [
        _warn("plausibility", CONSEQUENCE, w) for w in rec.metadata.get("implausible", [])
    ]
    if damping == "auto" and chosen != "linear":
        warns.append(
            _warn(
                "model",
                INFO,
                f"linear damping alone does not describe this decay: the {chosen} model "
                f"lowers the BIC by {table['linear']['bic'] - table[chosen]['bic']:.1f}; "
                f"equivalent linear beta at {amp:g} rad: {eq['beta_per_s']:.4g} 1/s",
            )
        )
    if chosen == "coulomb":
        warns.append(
            _warn(
                "coulomb",
                CONSEQUENCE,
                "Coulomb friction: the equivalent linear damping diverges as the amplitude "
                "goes to zero (2 c / (pi omega_0 A)) and the rest state sticks; a linear "
                "theory of the rest state (the tongue) does not apply at small amplitude",
            )
        )
    if table[chosen]["ljung_box_p"] < 0.01:
        warns.append(
            _warn(
                "whiteness",
                INFO,
                f"residuals are not white (Ljung-Box p = "
                f"{table[chosen]['ljung_box_p']:.2g}): unmodelled dynamics or "
                f"correlated noise; uncertainties inflated by {infl:.2f}",
            )
        )
    betas = [v["beta"] for v in table.values() if v.get("beta") is not None]
    spread = max(betas) - min(betas) if len(betas) > 1 else 0.0
    checks = []
    for est in _cross_checks(prep, fit, chosen):
        d = est.to_dict()
        if est.beta is None and est.f_r is None:
            checks.append(d)
            continue
        for name, val, sig, ref, rsig in (
            ("beta", est.beta, est.beta_sigma, beta, bs),
            ("f_r", est.f_r, est.f_r_sigma, f_r, fs),
        ):
            if val is None:
                continue
            comb = math.hypot(sig or 0.0, rsig)
            d[f"{name}_difference"] = val - ref
            d[f"{name}_pull"] = (val - ref) / comb if comb > 0 else None
            if comb > 0 and abs(val - ref) > 3 * comb:
                # the peak methods assume linear damping at small amplitude: their
                # disagreement is information; the ODE fit's is a consequence
                small_amp = est.method in ("peak_exponential", "log_decrement")
                rank = INFO if small_amp else CONSEQUENCE
                warns.append(
                    _warn(
                        "cross_check",
                        rank,
                        f"{est.method} gives {name} = {val:.6g}, "
                        f"{abs(val - ref) / comb:.1f} combined sigma from the filter's "
                        f"{ref:.6g}",
                    )
                )
        checks.append(d)
    warns.sort(key=lambda w: 0 if w["rank"] == CONSEQUENCE else 1)
    return FitResult(
        source=rec.source,
        beta=beta,
        beta_sigma=bs,
        f_r=f_r,
        f_r_sigma=fs,
        beta_sigma_stat=bs_stat,
        beta_sigma_sys=bs_sys,
        f_r_sigma_stat=fs_stat,
        f_r_sigma_sys=fs_sys,
        systematics=systematics,
        cov=cov,
        damping_model=chosen,
        coefficients=coeffs,
        equivalent=eq,
        offset_rad=float(fit.params[2]),
        residual_rms_rad=float(np.sqrt(np.mean(fit.residuals**2))),
        noise_rad=noise,
        inflation=infl,
        samples=int(prep.t_s.size),
        models=table,
        beta_model_spread=spread,
        cross_checks=checks,
        warning_details=warns,
        event=None if event is None else event.to_dict(),
        reading=dict(rec.metadata),
        prep=prep,
        fit=fit,
    )


def _cross_checks(prep, fit, model) -> list[Estimate]:
    out = []
    for fn in (peak_exponential, log_decrement):
        try:
            out.append(fn(prep))
        except (RuntimeError, ValueError):
            pass
    # the ODE least-squares fit starts from the filter's answer (initial state and
    # parameters), so that it converges on large-amplitude decays
    p = fit.params
    g = {
        "theta0": float(fit.x0[0]),
        "omega_dot0": float(fit.x0[1]),
        "beta": float(p[0]),
        "omega0": float(p[1]),
        "offset": float(p[2]),
        "c": float(p[3]) if p.size > 3 else 0.0,
    }
    try:
        est = ode_least_squares(prep, g, model)
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
        est = Estimate(
            "ode_least_squares", None, None, extra={"ran": False, "reason": str(exc)[:200]}
        )
    out.append(est)
    return out


@dataclass(frozen=True, repr=False)
class CalibrationResult(ResultDisplay):
    """Calibration from one or several recordings (the schema's content).

    Attributes
    ----------
    per_file : list of FitResult
        One per decay (file, segment, group or event).
    beta, beta_sigma, f_r, f_r_sigma : float
        Combined estimate [1/s], [Hz] (the single decay's when there is
        one); the sigmas are totals.
    beta_sigma_stat, beta_sigma_sys, f_r_sigma_stat, f_r_sigma_sys : float
        Their statistical and systematic parts.
    cov : ndarray, shape (2, 2)
    beta_scatter, f_r_scatter : float or None
        Decay-to-decay standard deviation (several decays).
    damping_model : str
        The model chosen most often (`choose_model`).
    equivalent : dict
        Equivalent linear damping at the stated amplitude (combined).
    pulls : dict or None
        Pairwise pulls between decays (several decays).
    splits : list of dict
        Per recording: the events found and the stretches dropped.
    inputs : list of dict
        path and sha256 of each file.
    warning_details : list of dict
        kind, rank, text (consequences first).
    """

    per_file: list
    beta: float
    beta_sigma: float
    f_r: float
    f_r_sigma: float
    cov: np.ndarray
    beta_scatter: float | None
    f_r_scatter: float | None
    damping_model: str
    inputs: list
    warning_details: list
    beta_sigma_stat: float = 0.0
    beta_sigma_sys: float = 0.0
    f_r_sigma_stat: float = 0.0
    f_r_sigma_sys: float = 0.0
    equivalent: dict = field(default_factory=dict)
    pulls: dict | None = None
    splits: list = field(default_factory=list)

    @property
    def warnings(self) -> list[str]:
        """The warnings' texts, consequences first."""
        return [w["text"] for w in self.warning_details]

    def summary(self) -> str:
        """The facts ``interreality calibrate`` prints: each decay's fit, the combination."""
        lines = []
        for r in self.per_file:
            lines.append(
                f"{r.source}: f_r = {r.f_r:.6g} +- {r.f_r_sigma:.2g} Hz (stat "
                f"{r.f_r_sigma_stat:.2g}, sys {r.f_r_sigma_sys:.2g}), beta = {r.beta:.4g} +- "
                f"{r.beta_sigma:.2g} 1/s ({_model_text(r)}); {_eq_text(r.equivalent)}"
            )
        if len(self.per_file) > 1:
            worst = (self.pulls or {}).get("max_abs", {}).get("f_r")
            lines.append(
                f"combined: f_r = {self.f_r:.6g} +- {self.f_r_sigma:.2g} Hz (scatter "
                f"{self.f_r_scatter:.2g}), beta = {self.beta:.4g} +- {self.beta_sigma:.2g} "
                f"1/s ({self.damping_model} most often); {_eq_text(self.equivalent)}"
                + (f"; largest pull between decays {worst:.1f}" if worst is not None else "")
            )
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines) + "\n"

    def _facts(self) -> str:
        return (
            f"beta = {self.beta:.5g} +- {self.beta_sigma:.2g} 1/s, f_r = {self.f_r:.6g} +- "
            f"{self.f_r_sigma:.2g} Hz, {self.damping_model} damping, "
            f"{len(self.per_file)} recording(s)"
        )

    def to_dict(self, meta: dict | None = None) -> dict:
        """The calibration schema (the file and ``--json`` alike)."""
        first = self.per_file[0]
        same = [f for f in self.per_file if f.damping_model == self.damping_model]
        coeffs = (
            dict(first.coefficients)
            if len(self.per_file) == 1
            else {
                "beta_per_s": self.beta,
                "beta_per_s_sigma": self.beta_sigma,
                "quadratic_per_rad": float(
                    np.mean([f.coefficients["quadratic_per_rad"] for f in same])
                ),
                "quadratic_per_rad_sigma": None,
                "coulomb_rad_per_s2": float(
                    np.mean([f.coefficients["coulomb_rad_per_s2"] for f in same])
                ),
                "coulomb_rad_per_s2_sigma": None,
            }
        )
        d = {
            "schema": CALIBRATION_SCHEMA,
            "schema_version": CALIBRATION_SCHEMA_VERSION,
            "beta": self.beta,
            "beta_sigma": self.beta_sigma,
            "beta_sigma_stat": self.beta_sigma_stat,
            "beta_sigma_sys": self.beta_sigma_sys,
            "f_r": self.f_r,
            "f_r_sigma": self.f_r_sigma,
            "f_r_sigma_stat": self.f_r_sigma_stat,
            "f_r_sigma_sys": self.f_r_sigma_sys,
            "cov": self.cov.tolist(),
            "units": {
                "beta": "1/s",
                "f_r": "Hz",
                "cov": "[[1/s^2, Hz/s], [Hz/s, Hz^2]]",
                "quadratic_per_rad": "1/rad",
                "coulomb_rad_per_s2": "rad/s^2",
                "equivalent_linear_damping.beta_per_s": "1/s",
                "equivalent_linear_damping.amplitude_rad": "rad",
            },
            "damping_model": self.damping_model,
            "damping_coefficients": coeffs,
            "equivalent_linear_damping": self.equivalent,
            "residual_rms_rad": float(
                np.sqrt(np.mean([f.residual_rms_rad**2 for f in self.per_file]))
            ),
            "samples": int(sum(f.samples for f in self.per_file)),
            "inputs": self.inputs,
            "splits": self.splits,
            "per_file": [f.to_dict() for f in self.per_file],
            "combined": None,
            "pulls": self.pulls,
            "warnings": self.warnings,
            "warning_details": self.warning_details,
            "cross_checks": first.cross_checks
            if len(self.per_file) == 1
            else [{"source": f.source, "checks": f.cross_checks} for f in self.per_file],
        }
        if len(self.per_file) > 1:
            d["combined"] = {
                "beta": self.beta,
                "beta_sigma": self.beta_sigma,
                "beta_scatter": self.beta_scatter,
                "f_r": self.f_r,
                "f_r_sigma": self.f_r_sigma,
                "f_r_scatter": self.f_r_scatter,
                "n_files": len(self.per_file),
                "n_decays": len(self.per_file),
            }
        if meta:
            d.update(
                {
                    "software": meta.get("software"),
                    "version": meta.get("version"),
                    "command": meta.get("command"),
                    "time": meta.get("time"),
                }
            )
        return d


def _eq_text(eq: dict) -> str:
    txt = (
        f"equivalent linear beta at {eq['amplitude_rad']:g} rad = {eq['beta_per_s']:.4g} +- "
        f"{eq['beta_sigma']:.2g} 1/s"
    )
    if not eq["linear_theory_applies"]:
        txt += " (Coulomb: diverges as the amplitude goes to zero; no small-amplitude value)"
    return txt


def _model_text(r) -> str:
    c = r.coefficients if hasattr(r, "coefficients") else r["damping_coefficients"]
    m = r.damping_model if hasattr(r, "damping_model") else r["damping_model"]
    if m == "quadratic":
        return f"quadratic damping, c_q = {c['quadratic_per_rad']:.3g} 1/rad"
    if m == "coulomb":
        return f"Coulomb friction, c_c = {c['coulomb_rad_per_s2']:.3g} rad/s^2"
    return "linear damping"


def _combine(values, stat, sys_):
    """Inverse-variance mean (total weights) with its statistical and systematic parts."""
    v, s, y = (np.asarray(a, float) for a in (values, stat, sys_))
    tot = np.hypot(s, y)
    tot = np.where(tot > 0, tot, np.min(tot[tot > 0]) if np.any(tot > 0) else 1.0)
    w = 1.0 / tot**2
    m = float(np.sum(w * v) / w.sum())
    st = float(math.sqrt(np.sum(w**2 * s**2)) / w.sum())
    common = float(np.sum(w * y) / w.sum())
    n = v.size
    chi2 = float(np.sum(w * (v - m) ** 2) / (n - 1))
    excess = math.sqrt(max(0.0, chi2 - 1.0) / w.sum())
    sy = math.hypot(common, excess)
    return m, st, sy, chi2


def _pulls(fits) -> dict:
    out = {"beta": [], "f_r": [], "beta_eq": []}
    for a, b in itertools.combinations(range(len(fits)), 2):
        fa, fb = fits[a], fits[b]
        for name, va, sa, vb, sb in (
            ("beta", fa.beta, fa.beta_sigma, fb.beta, fb.beta_sigma),
            ("f_r", fa.f_r, fa.f_r_sigma, fb.f_r, fb.f_r_sigma),
            (
                "beta_eq",
                fa.equivalent["beta_per_s"],
                fa.equivalent["beta_sigma"],
                fb.equivalent["beta_per_s"],
                fb.equivalent["beta_sigma"],
            ),
        ):
            s = math.hypot(sa, sb)
            out[name].append(
                {"a": fa.source, "b": fb.source, "pull": (va - vb) / s if s > 0 else None}
            )
    out["max_abs"] = {
        k: max((abs(p["pull"]) for p in v if p["pull"] is not None), default=None)
        for k, v in out.items()
    }
    return out


def calibrate(
    paths,
    options: ReadOptions | None = None,
    damping: str = "auto",
    *,
    at_amplitude_rad: float = AMPLITUDE_OF_INTEREST_RAD,
    split: bool = True,
    progress=None,
) -> CalibrationResult:
    """Calibrate beta and f_r from one or several free-decay files.

    Parameters
    ----------
    paths : sequence of str or Path
        Each file once (a file given twice is refused).
    options : ReadOptions, optional
        How to read every file.
    damping : {"auto", "linear", "quadratic", "coulomb"}
    at_amplitude_rad : float
        Amplitude at which the equivalent linear damping is stated, 0 < A < pi
        [rad] (default 0.3 rad, `stability.AMPLITUDE_OF_INTEREST_RAD`).
    split : bool
        Calibrate each free-decay event of a recording on its own (a new
        release, a push); False fits only the longest.
    progress : callable, optional
        ``progress(done, total, path)`` after each file [files].

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ident.RecordingError
        A file that cannot be read as a free decay, or given twice.
    ValueError
        Bad arguments.
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("FILE: expected at least one recording, found none")
    if not (math.isfinite(at_amplitude_rad) and 0 < at_amplitude_rad < math.pi):
        raise ValueError(
            f"at-amplitude: expected an amplitude in (0, pi) rad, found {at_amplitude_rad!r}"
        )
    seen = {}
    for p in paths:
        key = p.resolve() if p.exists() else p
        if key in seen:
            raise RecordingError(
                f"{p}: given twice (also as {seen[key]}); expected each recording once"
            )
        seen[key] = p
    opts = options or ReadOptions()
    fits, inputs, splits = [], [], []
    for n_done, p in enumerate(paths, 1):
        recs = read_recording(p, opts)
        inputs.append({"path": str(p), "sha256": sha256_file(p)})
        for r in recs:
            if opts.accept_implausible:
                found = check_plausible(r, accept=True)
                if found:
                    r.metadata["implausible"] = found
            events, dropped, f0 = split_events(r)
            if not split:
                events = [max(events, key=lambda e: e.cycles)]
            splits.append(
                {
                    "source": r.source,
                    "events": [e.to_dict() for e in events],
                    "dropped": dropped,
                }
            )
            for k, ev in enumerate(events):
                rr = r
                if len(events) > 1:
                    rr = Recording(
                        r.t_s,
                        r.theta_rad,
                        r.sigma_rad,
                        r.resolution_rad,
                        f"{r.source} event {k + 1}/{len(events)} "
                        f"(t {ev.t_start_s:.4g}-{ev.t_stop_s:.4g} s)",
                        r.metadata,
                    )
                fits.append(
                    calibrate_recording(
                        rr, damping, event=ev, freq_hz=f0, at_amplitude_rad=at_amplitude_rad
                    )
                )
        if progress is not None:
            progress(n_done, len(paths), p)
    warns = [dict(w, text=f"{f.source}: {w['text']}") for f in fits for w in f.warning_details]
    for s in splits:
        if len(s["events"]) > 1:
            starts = ", ".join(f"{e['t_start_s']:.4g}" for e in s["events"])
            warns.append(
                _warn(
                    "events",
                    INFO,
                    f"{s['source']}: {len(s['events'])} separate free decays found "
                    f"(starting at t = {starts} s), each calibrated and combined",
                )
            )
    if len(fits) == 1:
        f = fits[0]
        warns.sort(key=lambda w: 0 if w["rank"] == CONSEQUENCE else 1)
        return CalibrationResult(
            fits,
            f.beta,
            f.beta_sigma,
            f.f_r,
            f.f_r_sigma,
            f.cov,
            None,
            None,
            f.damping_model,
            inputs,
            warns,
            f.beta_sigma_stat,
            f.beta_sigma_sys,
            f.f_r_sigma_stat,
            f.f_r_sigma_sys,
            dict(f.equivalent),
            None,
            splits,
        )
    b = np.array([f.beta for f in fits])
    fr = np.array([f.f_r for f in fits])
    bm, bst, bsy, chi_b = _combine(
        b, [f.beta_sigma_stat for f in fits], [f.beta_sigma_sys for f in fits]
    )
    fm, fst, fsy, chi_f = _combine(
        fr, [f.f_r_sigma_stat for f in fits], [f.f_r_sigma_sys for f in fits]
    )
    em, est_, esy, _ = _combine(
        [f.equivalent["beta_per_s"] for f in fits],
        [f.equivalent["beta_sigma_stat"] for f in fits],
        [f.equivalent["beta_sigma_sys"] for f in fits],
    )
    sb, sf = float(np.std(b, ddof=1)), float(np.std(fr, ddof=1))
    bsig, fsig = math.hypot(bst, bsy), math.hypot(fst, fsy)
    n = len(fits)
    rho = float(np.corrcoef(b, fr)[0, 1]) if n > 2 and sb > 0 and sf > 0 else 0.0
    cov = np.array([[bsig**2, rho * bsig * fsig], [rho * bsig * fsig, fsig**2]])
    chosen = choose_model([f.damping_model for f in fits])
    eq = dict(fits[0].equivalent)
    eq.update(
        beta_per_s=em,
        beta_sigma=math.hypot(est_, esy),
        beta_sigma_stat=est_,
        beta_sigma_sys=esy,
        linear_theory_applies=all(f.equivalent["linear_theory_applies"] for f in fits),
    )
    for k in ("linear_per_s", "quadratic_per_s", "coulomb_per_s"):
        eq[k] = float(np.mean([f.equivalent[k] for f in fits]))
    lims = [f.equivalent["small_amplitude_limit_per_s"] for f in fits]
    eq["small_amplitude_limit_per_s"] = None if None in lims else float(np.mean(lims))
    eq["small_amplitude_limit"] = "finite" if None not in lims else "diverges"
    pulls = _pulls(fits)
    if chi_b > 9:
        warns.append(
            _warn(
                "scatter",
                INFO,
                f"beta differs between decays beyond their uncertainties "
                f"(scatter {sb:.4g} 1/s, reduced chi^2 {chi_b:.1f}): counted as a "
                "systematic uncertainty",
            )
        )
    worst = pulls["max_abs"]["f_r"]
    if worst is not None and worst > 3:
        warns.append(
            _warn(
                "pulls",
                CONSEQUENCE,
                f"f_r of two decays differ by {worst:.1f} sigma: not the same pendulum, or a "
                "systematic effect the uncertainty does not hold",
            )
        )
    warns.sort(key=lambda w: 0 if w["rank"] == CONSEQUENCE else 1)
    return CalibrationResult(
        fits,
        bm,
        bsig,
        fm,
        fsig,
        cov,
        sb,
        sf,
        chosen,
        inputs,
        warns,
        bst,
        bsy,
        fst,
        fsy,
        eq,
        pulls,
        splits,
    )
