"""Calibration of beta and f_r from free decays: the job behind ``interreality calibrate``.

For each recording: read (`ident.io`), prepare (`ident.prepare`), first
guesses (`ident.methods`), then the filterpy estimator (`ident.ukf`) for
each damping model asked. With ``damping="auto"`` the three models (linear,
linear + quadratic, linear + Coulomb) are compared by the Bayesian
information criterion of the filter's innovations, BIC = -2 ln L + k ln n,
and by the whiteness of the residuals (Ljung-Box); an extra term is kept
only when it lowers the BIC by more than 10. The measurement noise starts
from the encoder resolution (q^2 / 12) or the noise of the second
differences, and is re-estimated from the residuals when the model misses
by more than that. Standard uncertainties come from the filter's final
covariance, inflated by sqrt((1 + r1) / (1 - r1)) when the residuals are
positively correlated at lag 1 (r1), so that correlated misfit is not
counted as independent information.

Cross-checks, reported beside: the paper's exponential fit to the peaks, the
logarithmic decrement, and a least-squares fit of the ODE's solution;
disagreement beyond 3 combined standard uncertainties is a warning.

Several recordings give per-file results and a combined estimate (inverse
variance weighted mean) whose uncertainty adds the run-to-run scatter as a
systematic term.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import stats

from stability import CALIBRATION_SCHEMA, CALIBRATION_SCHEMA_VERSION, sha256_file

from .io import ReadOptions, Recording, read_recording
from .methods import (
    Estimate,
    frequency_guess,
    log_decrement,
    ode_least_squares,
    peak_exponential,
)
from .prepare import PreparedDecay, prepare_decay
from .ukf import DAMPING_MODELS, UKFFit, ukf_fit

__all__ = ["FitResult", "CalibrationResult", "calibrate_recording", "calibrate", "ljung_box"]

BIC_MARGIN = 10.0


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


@dataclass(frozen=True)
class FitResult:
    """Calibration of one recording.

    Attributes
    ----------
    source : str
    beta, beta_sigma, f_r, f_r_sigma : float
        [1/s], [Hz].
    cov : ndarray, shape (2, 2)
        Covariance of (beta, f_r).
    damping_model : str
    coefficients : dict
        beta_per_s, quadratic_per_rad, coulomb_rad_per_s2 with their sigmas.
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
        Per model: log_likelihood, bic, ljung_box_p, beta, f_r.
    beta_model_spread : float
        Largest difference of beta between the models fitted [1/s].
    cross_checks : list of dict
    warnings : list of str
    prep : PreparedDecay
    fit : UKFFit
    """

    source: str
    beta: float
    beta_sigma: float
    f_r: float
    f_r_sigma: float
    cov: np.ndarray
    damping_model: str
    coefficients: dict
    offset_rad: float
    residual_rms_rad: float
    noise_rad: float
    inflation: float
    samples: int
    models: dict
    beta_model_spread: float
    cross_checks: list
    warnings: list
    prep: PreparedDecay = field(repr=False)
    fit: UKFFit = field(repr=False)

    def to_dict(self) -> dict:
        """The per-file part of the calibration schema."""
        return {
            "source": self.source,
            "beta": self.beta,
            "beta_sigma": self.beta_sigma,
            "f_r": self.f_r,
            "f_r_sigma": self.f_r_sigma,
            "cov": self.cov.tolist(),
            "damping_model": self.damping_model,
            "damping_coefficients": self.coefficients,
            "offset_rad": self.offset_rad,
            "residual_rms_rad": self.residual_rms_rad,
            "noise_rad": self.noise_rad,
            "uncertainty_inflation": self.inflation,
            "samples": self.samples,
            "release_s": self.prep.t0_s,
            "decimation": self.prep.decimation,
            "cycles": self.prep.n_cycles,
            "models": self.models,
            "beta_model_spread": self.beta_model_spread,
            "cross_checks": self.cross_checks,
            "warnings": self.warnings,
        }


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


def calibrate_recording(rec: Recording, damping: str = "auto") -> FitResult:
    """Calibrate one recording.

    Parameters
    ----------
    rec : Recording
    damping : {"auto", "linear", "quadratic", "coulomb"}

    Returns
    -------
    FitResult
    """
    if damping != "auto" and damping not in DAMPING_MODELS:
        raise ValueError(f"damping: expected auto, {', '.join(DAMPING_MODELS)}, found {damping!r}")
    prep = prepare_decay(rec)
    guess = _guess(prep)
    models = DAMPING_MODELS if damping == "auto" else (damping,)
    n = prep.t_s.size
    # The reference noise: the linear model's (re-estimated from its residuals).
    # Every model is scored at that one noise level, so that the likelihoods compare.
    ref_fit, ref_noise = _fit_model(
        prep, guess, "linear" if "linear" in models else models[0], prep.noise_rad
    )
    scored = {}
    for m in models:
        fit = (
            ref_fit
            if m == ref_fit.model
            else ukf_fit(
                prep.t_s,
                prep.theta_rad,
                guess,
                model=m,
                noise_rad=ref_noise,
                sigma_rad=prep.sigma_rad,
            )
        )
        scored[m] = fit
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
    for m in models:
        if m != chosen and table[m]["physical"] and table[m]["bic"] < best - BIC_MARGIN:
            chosen, best = m, table[m]["bic"]
    if chosen == ref_fit.model:
        fits = {chosen: (ref_fit, ref_noise)}
    else:
        fits = {chosen: _fit_model(prep, guess, chosen, ref_noise)}
        if float(fits[chosen][0].params[3]) < 0:  # unphysical after the final fit
            chosen = ref_fit.model
            fits = {chosen: (ref_fit, ref_noise)}
    fit, noise = fits[chosen]
    r1 = _lag1(fit.residuals)
    infl = math.sqrt((1 + r1) / (1 - r1)) if 0 < r1 < 0.999 else 1.0
    cov_p = fit.cov * infl**2
    j = np.diag([1.0, 1.0 / (2 * math.pi)])
    cov = j @ cov_p[:2, :2] @ j
    beta, f_r = float(fit.params[0]), float(fit.params[1] / (2 * math.pi))
    bs, fs = float(math.sqrt(cov[0, 0])), float(math.sqrt(cov[1, 1]))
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
    warnings = []
    if damping == "auto" and chosen != "linear":
        warnings.append(
            f"linear damping alone does not describe this decay: the {chosen} model "
            f"lowers the BIC by {table['linear']['bic'] - table[chosen]['bic']:.1f}"
        )
    if table[chosen]["ljung_box_p"] < 0.01:
        warnings.append(
            f"residuals are not white (Ljung-Box p = "
            f"{table[chosen]['ljung_box_p']:.2g}): unmodelled dynamics or "
            "correlated noise; uncertainties inflated by "
            f"{infl:.2f}"
        )
    spread = (
        max(v["beta"] for v in table.values()) - min(v["beta"] for v in table.values())
        if len(table) > 1
        else 0.0
    )
    checks = []
    for est in _cross_checks(prep, guess, chosen):
        d = est.to_dict()
        for name, val, sig, ref, rsig in (
            ("beta", est.beta, est.beta_sigma, beta, bs),
            ("f_r", est.f_r, est.f_r_sigma, f_r, fs),
        ):
            if val is None:
                continue
            comb = math.hypot(sig or 0.0, rsig)
            d[f"{name}_difference"] = val - ref
            if comb > 0 and abs(val - ref) > 3 * comb:
                warnings.append(
                    f"{est.method} gives {name} = {val:.6g}, "
                    f"{abs(val - ref) / comb:.1f} combined sigma from the filter's "
                    f"{ref:.6g}"
                )
        checks.append(d)
    return FitResult(
        source=rec.source,
        beta=beta,
        beta_sigma=bs,
        f_r=f_r,
        f_r_sigma=fs,
        cov=cov,
        damping_model=chosen,
        coefficients=coeffs,
        offset_rad=float(fit.params[2]),
        residual_rms_rad=float(np.sqrt(np.mean(fit.residuals**2))),
        noise_rad=noise,
        inflation=infl,
        samples=int(prep.t_s.size),
        models=table,
        beta_model_spread=spread,
        cross_checks=checks,
        warnings=warnings,
        prep=prep,
        fit=fit,
    )


def _cross_checks(prep, guess, model) -> list[Estimate]:
    out = []
    for fn in (peak_exponential, log_decrement):
        try:
            out.append(fn(prep))
        except (RuntimeError, ValueError):
            pass
    g = dict(guess)
    try:
        out.append(ode_least_squares(prep, g, model))
    except (RuntimeError, ValueError, np.linalg.LinAlgError):
        pass
    return out


@dataclass(frozen=True)
class CalibrationResult:
    """Calibration from one or several recordings (the schema's content).

    Attributes
    ----------
    per_file : list of FitResult
    beta, beta_sigma, f_r, f_r_sigma : float
        Combined estimate [1/s], [Hz] (the single file's when there is one).
    cov : ndarray, shape (2, 2)
    beta_scatter, f_r_scatter : float or None
        Run-to-run standard deviation (several files).
    damping_model : str
        The model chosen most often.
    inputs : list of dict
        path and sha256 of each file.
    warnings : list of str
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
    warnings: list

    def to_dict(self, meta: dict | None = None) -> dict:
        """The calibration schema (the file and ``--json`` alike)."""
        first = self.per_file[0]
        coeffs = (
            dict(first.coefficients)
            if len(self.per_file) == 1
            else {
                "beta_per_s": self.beta,
                "beta_per_s_sigma": self.beta_sigma,
                "quadratic_per_rad": float(
                    np.mean([f.coefficients["quadratic_per_rad"] for f in self.per_file])
                ),
                "quadratic_per_rad_sigma": None,
                "coulomb_rad_per_s2": float(
                    np.mean([f.coefficients["coulomb_rad_per_s2"] for f in self.per_file])
                ),
                "coulomb_rad_per_s2_sigma": None,
            }
        )
        d = {
            "schema": CALIBRATION_SCHEMA,
            "schema_version": CALIBRATION_SCHEMA_VERSION,
            "beta": self.beta,
            "beta_sigma": self.beta_sigma,
            "f_r": self.f_r,
            "f_r_sigma": self.f_r_sigma,
            "cov": self.cov.tolist(),
            "units": {
                "beta": "1/s",
                "f_r": "Hz",
                "cov": "[[1/s^2, Hz/s], [Hz/s, Hz^2]]",
                "quadratic_per_rad": "1/rad",
                "coulomb_rad_per_s2": "rad/s^2",
            },
            "damping_model": self.damping_model,
            "damping_coefficients": coeffs,
            "residual_rms_rad": float(
                np.sqrt(np.mean([f.residual_rms_rad**2 for f in self.per_file]))
            ),
            "samples": int(sum(f.samples for f in self.per_file)),
            "inputs": self.inputs,
            "per_file": [f.to_dict() for f in self.per_file],
            "combined": None,
            "warnings": self.warnings,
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


def calibrate(
    paths, options: ReadOptions | None = None, damping: str = "auto", *, progress=None
) -> CalibrationResult:
    """Calibrate beta and f_r from one or several free-decay files.

    Parameters
    ----------
    paths : sequence of str or Path
    options : ReadOptions, optional
        How to read every file.
    damping : {"auto", "linear", "quadratic", "coulomb"}
    progress : callable, optional
        ``progress(done, total, path)`` after each file [files].

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ident.RecordingError
        A file that cannot be read as a free decay.
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("FILE: expected at least one recording, found none")
    fits = []
    inputs = []
    for k, p in enumerate(paths):
        recs = read_recording(p, options)
        inputs.append({"path": str(p), "sha256": sha256_file(p)})
        fits.extend(calibrate_recording(r, damping) for r in recs)
        if progress is not None:
            progress(k + 1, len(paths), p)
    warnings = [f"{f.source}: {w}" for f in fits for w in f.warnings]
    if len(fits) == 1:
        f = fits[0]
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
            warnings,
        )
    b = np.array([f.beta for f in fits])
    fr = np.array([f.f_r for f in fits])
    wb = 1 / np.array([f.beta_sigma for f in fits]) ** 2
    wf = 1 / np.array([f.f_r_sigma for f in fits]) ** 2
    bm, fm = float(np.sum(wb * b) / wb.sum()), float(np.sum(wf * fr) / wf.sum())
    sb, sf = float(np.std(b, ddof=1)), float(np.std(fr, ddof=1))
    n = len(fits)
    bsig = math.sqrt(1 / wb.sum() + sb**2 / n)
    fsig = math.sqrt(1 / wf.sum() + sf**2 / n)
    rho = float(np.corrcoef(b, fr)[0, 1]) if n > 2 else 0.0
    cov = np.array([[bsig**2, rho * bsig * fsig], [rho * bsig * fsig, fsig**2]])
    models = [f.damping_model for f in fits]
    chosen = max(set(models), key=models.count)
    chi_b = float(np.sum(wb * (b - bm) ** 2) / (n - 1))
    if chi_b > 9:
        warnings.append(
            f"beta differs between recordings beyond their uncertainties "
            f"(scatter {sb:.4g} 1/s, reduced chi^2 {chi_b:.1f}): counted as a "
            "systematic uncertainty"
        )
    return CalibrationResult(fits, bm, bsig, fm, fsig, cov, sb, sf, chosen, inputs, warnings)
