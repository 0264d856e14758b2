"""Accuracy and calibration of the tongue identification over many seeds. Prints its figures.

    python benchmarks/bench_ident_accuracy.py              # 32 seeds of three truths
    python benchmarks/bench_ident_accuracy.py --seeds 16   # fewer
    python benchmarks/bench_ident_accuracy.py --residuals  # the growth model run by run

A fixed design, the one of tests/test_tongue_fit.py's calibration test: runs
from phi0 = 0.03 rad in bands of +-0.04 (step 0.01) about the truth's own
sampled edges at abar 0.4, on the sim backend (encoder 4096 counts, noise
2e-3 rad, run k of seed s seeded 1000 s + k), fitted with evidence "growth"
and the delays 0..truth's delay. For each truth: the RMS of the pulls
(estimate - truth) / sigma of f_r and beta (1 for calibrated sigmas: with n
seeds its 95 % range is sqrt(chi2_n(0.025) / n) to sqrt(chi2_n(0.975) / n)),
their mean and standard deviation, the errors of f_r and beta (RMS, mean,
largest) and how often the delay is right.

``--residuals``: at each design point, over the seeds whose run entered by
its growth rate, the measured rate g against the model's prediction at the
truth (ln(rho(M)) / dt plus the cubic terms' shift,
`ident.tongue_envelope.landau_shift`, times the noise's compression,
`~.noise_compression`): the mean of g - prediction, the
standard deviation of g, the RMS of the classifier's SE and of the wander's
standard deviation (`ident.tongue_envelope.wander_variance`), and the RMS of
(g - prediction) / sqrt(se^2 + v_wander) (1 when both are right).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from scipy.stats import chi2

F_NOM, B_NOM, DT = 1.57, 0.45, 0.035
#: (f_r [Hz], beta [1/s], delay [steps]) against the nominal 1.57 Hz, 0.45 1/s
TRUTHS = ((1.55, 0.35, 0), (1.60, 0.60, 1), (1.59, 0.30, 2))


def campaign(f_true, b_true, delay, seed, rows=(0.4,), span=0.04, step=0.01, noise=2e-3):
    """The band design's runs on the sim backend, as `ident.TongueData`."""
    from ident import TongueData, band_points, undithered_quantum
    from rig import RunSpec, SimOptions, run_experiment
    from stability import LoopParameters

    W, A = band_points(rows, B_NOM, F_NOM, DT, f_true, b_true, delay, span, step)
    cols = {k: [] for k in ("s", "g", "se", "x")}
    for k, (w, a) in enumerate(zip(W, A, strict=True)):
        sim = SimOptions(
            true_f_r_hz=f_true,
            true_beta_per_s=b_true,
            actuator_delay_steps=delay,
            noise_rad=noise,
            counts_per_rev=4096,
            seed=seed * 1000 + k,
        )
        f = run_experiment(
            RunSpec(LoopParameters.from_abar(w, a), phi0_rad=0.03, sim=sim), None
        ).result.final
        for key, v in zip(cols, (f.state, f.growth_per_s, f.growth_se_per_s, f.X_rad), strict=True):
            cols[key].append(np.nan if v is None else v)
    return TongueData(
        W,
        A,
        cols["s"],
        cols["g"],
        cols["se"],
        B_NOM,
        F_NOM,
        DT,
        X_rad=cols["x"],
        quantum_rad=undithered_quantum(4096, noise),
        noise_rad=noise or None,
    )


def residuals(n: int) -> None:
    """The growth model run by run at each truth (the module's ``--residuals``)."""
    from ident.tongue_model import _Model
    from stability.sampled_many import spectral_radius_many

    for f_true, b_true, delay in TRUTHS:
        print(f"truth {f_true} Hz, {b_true} 1/s, delay {delay}:")
        u = np.array([f_true / F_NOM - 1, np.log(b_true / B_NOM), 0.0, np.log(0.01), 0.0])
        rows = {}
        for s in range(n):
            data = campaign(f_true, b_true, delay, 100 + s)
            m = _Model(data, delay, 1e-3, 3.0, 0.0, "growth")
            m.set_landau(u)
            mm = m.gauss | m.cens
            w = m.w[mm]
            gth = (
                np.log(
                    spectral_radius_many(
                        w * F_NOM / f_true,
                        m.rows[m.row[mm]],
                        B_NOM,
                        f_true,
                        DT,
                        delay_steps=delay,
                        beta_r=b_true,
                    )
                )
                / DT
            )
            for k in np.nonzero(m.gauss[mm])[0]:
                rows.setdefault(round(float(w[k]), 4), []).append(
                    (
                        m.g[mm][k],
                        m.se[mm][k],
                        (gth[k] + m.landau[k]) * m.kappa[k],
                        m.wander[k],
                        gth[k],
                    )
                )
        for w in sorted(rows):
            g, se, pred, wv, lin = np.array(rows[w]).T
            z = (g - pred) / np.sqrt(se**2 + wv)
            print(
                f"  wbar {w:.4f}: {g.size:2d} runs, ln(rho)/dt {lin[0]:+.4f}, predicted "
                f"{pred.mean():+.4f}, g - prediction {np.mean(g - pred):+.4f}, sd g "
                f"{np.std(g, ddof=1) if g.size > 1 else np.nan:.4f}, RMS se "
                f"{np.sqrt(np.mean(se**2)):.4f}, wander {np.sqrt(np.mean(wv)):.4f} | z RMS "
                f"{np.sqrt(np.mean(z**2)):.2f}",
                flush=True,
            )


def main() -> None:
    from ident import fit_tongue

    n = int(sys.argv[sys.argv.index("--seeds") + 1]) if "--seeds" in sys.argv else 32
    if "--residuals" in sys.argv:
        print(f"{n} seeds a truth; load average {os.getloadavg()[0]:.1f}")
        residuals(n)
        return
    lo, hi = np.sqrt(chi2.ppf([0.025, 0.975], n) / n)
    print(
        f"{n} seeds a truth; calibrated sigmas give a pull RMS in [{lo:.2f}, {hi:.2f}] "
        f"(95 %); load average {os.getloadavg()[0]:.1f}"
    )
    for f_true, b_true, delay in TRUTHS:
        t = time.perf_counter()
        P = []
        for s in range(n):
            fit = fit_tongue(
                campaign(f_true, b_true, delay, 100 + s), delay_max=delay, evidence="growth"
            )
            P.append(
                (
                    (fit.f_r - f_true) / fit.f_r_sigma,
                    (fit.beta - b_true) / fit.beta_sigma,
                    fit.f_r / f_true - 1,
                    fit.beta / b_true - 1,
                    fit.delay_steps == delay,
                )
            )
        P = np.array(P, float)
        right = P[:, 4] == 1
        rms = np.sqrt(np.mean(P[:, :2] ** 2, axis=0))
        rms_right = np.sqrt(np.mean(P[right, :2] ** 2, axis=0))
        print(
            f"truth {f_true} Hz, {b_true} 1/s, delay {delay}: pull RMS f_r {rms[0]:.2f}, beta "
            f"{rms[1]:.2f} (delay right: {rms_right[0]:.2f}, {rms_right[1]:.2f}); mean "
            f"{P[:, 0].mean():+.2f}, {P[:, 1].mean():+.2f}; sd {P[:, 0].std(ddof=1):.2f}, "
            f"{P[:, 1].std(ddof=1):.2f} | f_r error RMS {100 * np.sqrt(np.mean(P[:, 2] ** 2)):.3f} "
            f"%, mean {100 * P[:, 2].mean():+.3f} %, largest {100 * np.abs(P[:, 2]).max():.3f} % "
            f"| beta error RMS {100 * np.sqrt(np.mean(P[:, 3] ** 2)):.2f} %, mean "
            f"{100 * P[:, 3].mean():+.2f} %, largest {100 * np.abs(P[:, 3]).max():.2f} % | delay "
            f"right {int(right.sum())}/{n} | {time.perf_counter() - t:.0f} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
