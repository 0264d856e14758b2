"""Benchmark of the calibration and of the identification from the tongue. Prints its figures.

    python benchmarks/bench_ident.py            # the decay calibration
    python benchmarks/bench_ident.py --tongue   # adaptive identification from the tongue
    python benchmarks/bench_ident.py --tongue-step   # the time of one inference step
    python benchmarks/bench_ident.py --tongue --explore-grid   # the grid posterior's design
    python benchmarks/bench_ident.py --tongue --seed 2 --no-grid   # other noise, no grid run
    python benchmarks/bench_ident.py --tongue --no-grid --rel-target 0.001 --budget 120
                                                # campaigns to sigma(f_r)/f_r < 0.1 %

One damping model, the full fit (preparation, UKF passes, RTS smoother,
noise re-estimation, cross-checks), best of three after a warm-up:
a 15 s decay sampled every 35 ms (target < 1 s) and a 20 s decay at 1 kHz
(target < 10 s), both 4096-count encoders released from 0.3 rad; and the
full --damping auto comparison of three models for each.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.integrate import solve_ivp

from ident import Recording, calibrate_recording


def decay(dt, duration, cpr=4096, beta=0.45, f=1.57, th0=0.3):
    w0 = 2 * math.pi * f
    t = np.arange(0, duration, dt)
    y = solve_ivp(
        lambda _t, y: [y[1], -2 * beta * y[1] - w0 * w0 * math.sin(y[0])],
        (0, duration),
        [th0, 0.0],
        t_eval=t,
        method="DOP853",
        rtol=1e-11,
        atol=1e-12,
    ).y[0]
    q = 2 * math.pi / cpr
    return Recording(t, q * np.round(y / q), None, q, "bench")


def best(fn, n=3):
    fn()
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return min(out)


#: truths of the tongue benchmark (f_r [Hz], beta [1/s], delay [steps], quadratic [1/rad],
#: Coulomb [rad/s^2]) against the nominal 1.57 Hz, 0.45 1/s: f_r off 1-3 %, beta off 20-50 %
TRUTHS = (
    (1.60, 0.60, 1, 0.0, 0.0),
    (1.55, 0.35, 0, 0.0, 0.0),
    (1.61, 0.65, 2, 0.05, 0.0),
    (1.54, 0.56, 1, 0.0, 0.02),
    (1.59, 0.30, 2, 0.0, 0.0),
)


#: the simulated encoder's noise [rad] (4096 counts, dithered by it): the fits' noise zone
NOISE_RAD = 2e-3
#: the lever's a_r of the campaigns' runs (a_v = abar^2 / a_r), as the design and the fits know it
A_R = 1.0


def _beta_truth(truth, amplitude_rad):
    """The truth's beta as a linear fit measures it: the equivalent linear beta at the amplitude."""
    from stability import DampingModel
    from stability.damping_model import equivalent_linear_beta

    f, b, _d, q, c = truth
    if not (q or c) or not amplitude_rad:
        return b
    return equivalent_linear_beta(DampingModel(b, q, c), amplitude_rad, 2 * np.pi * f).beta_per_s


def _tongue_data(runs):
    from ident import TongueData

    def num(v):
        return np.nan if v is None else v

    r = [x for x in runs if x.state is not None]
    return TongueData(
        [x.wbar for x in r],
        [x.abar for x in r],
        [x.state for x in r],
        [num(x.growth_per_s) for x in r],
        [num(x.growth_se_per_s) for x in r],
        0.45,
        1.57,
        0.035,
        a_r=A_R,
        X_rad=[num(x.X_rad) for x in r],
        noise_rad=NOISE_RAD,
    )


def _sim(truth, seed):
    from rig import SimOptions

    f, b, d, q, c = truth
    return SimOptions(
        counts_per_rev=4096,
        noise_rad=NOISE_RAD,
        actuator_delay_steps=d,
        quadratic_per_rad=q,
        coulomb_rad_per_s2=c,
        true_beta_per_s=b,
        true_f_r_hz=f,
        seed=seed,
    )


def _grid_points():
    """The full grid's runs: every 0.01 in wbar between the design's outer seeds of each row."""
    from ident import TongueDesign

    design = TongueDesign(0.45, 1.57, 0.035)
    W, A = [], []
    for j in range(design.rows.size):
        lo, _mid, hi = design.seed[3 * j : 3 * j + 3]
        w = np.arange(lo[0], hi[0] + 1e-9, 0.01)
        W += list(w)
        A += [lo[1]] * w.size
    return W, A


def tongue(budget=45, rel_target=0.002, seed=1, grid_truths=1, explore="bisect") -> None:
    """Adaptive campaigns on the sim backend against the truths; a full grid for the ratio.

    The ratio is defined on the region the design covers (the seed's outer runs of each
    row): the grid's runs there at step 0.01 in wbar, its sigma(f_r)/f_r with all of
    them, and two ratios: at the target (the grid's runs over the design's runs to
    sigma(f_r)/f_r < 0.2 %, a lower bound when the grid never gets there) and at equal
    precision (the grid's runs over the design's runs to the grid's own final sigma).
    """
    import os
    import tempfile
    from pathlib import Path

    from ident import TongueDesign, fit_tongue
    from reports.identification_campaign import campaign_fit
    from rig import AdaptiveChoice, AdaptiveSpec, adaptive_campaign
    from stability import LoopParameters

    tmp = Path(tempfile.mkdtemp())
    t_start, c_start = time.perf_counter(), time.process_time()
    print(
        f"truth (f_r, beta, delay, quad, coul) | runs to sigma(f_r)/f_r < {100 * rel_target:g} %"
        f" (budget {budget}) | f_r err % (z) |"
        " beta err % (z) | delay (its ln L margin over the runner-up) | step s median / max,"
        f" wall (CPU); load average {os.getloadavg()[0]:.1f}"
    )
    rows = []
    traces = []
    grid_w, grid_a = _grid_points()
    for n, truth in enumerate(TRUTHS):
        design = TongueDesign(
            0.45,
            1.57,
            0.035,
            target_sigma_fr=rel_target * truth[0],
            explore=explore,
            noise_rad=NOISE_RAD,
            phi0_rad=0.03,
            a_r=A_R,
        )
        times = []
        trace = []  # (runs, sigma(f_r)/f_r) of each update with a fit
        traces.append(trace)

        cpus = []

        def chooser(runs, remaining, design=design, times=times, trace=trace, cpus=cpus):
            d = _tongue_data(runs) if runs else None
            args = (
                ([], [], [])
                if d is None
                else (d.wbar, d.abar, d.state, d.growth_per_s, d.growth_se_per_s)
            )
            c0 = time.process_time()
            if d is None:
                st = design.step([], [], [], remaining=remaining)
            else:
                st = design.step(*args, remaining=remaining, X_rad=d.X_rad)
            if st.fit is not None:
                times.append(st.elapsed_s)
                cpus.append(time.process_time() - c0)
                if math.isfinite(st.fit.f_r_sigma):
                    trace.append((len(runs), st.fit.f_r_sigma / st.fit.f_r))
            return AdaptiveChoice(st.wbar, st.abar, st.to_dict(), st.stop)

        spec = AdaptiveSpec(
            LoopParameters(), "sim", budget, 45.0, 0.03, A_R, _sim(truth, 1000 * seed + 97 * n)
        )
        res = adaptive_campaign(spec, chooser, tmp / f"a{n}")
        # the final fit as `identify --adaptive` makes it (`campaign_fit`: every delay, from
        # its own grid since the runs' noise is known)
        fit = campaign_fit(_tongue_data(res.runs), design.last_fit, 2, "growth")
        ef = (fit.f_r / truth[0] - 1) * 100
        zf = (fit.f_r - truth[0]) / fit.f_r_sigma
        # with friction beyond linear, the truth of beta is the equivalent linear damping at
        # the amplitude the growth rates were measured at (fit.beta_amplitude_rad)
        b_true = _beta_truth(truth, fit.beta_amplitude_rad)
        eb = (fit.beta / b_true - 1) * 100
        zb = (fit.beta - b_true) / fit.beta_sigma
        reached = res.stopped == "targets"
        unb = res.last_update.get("unbracketed") or []
        rows.append((truth, len(res.runs), reached, ef, zf, eb, zb, fit.delay_steps))
        print(
            f"{truth} | {len(res.runs)}{'' if reached else ' (budget, not reached)'}"
            f" ({len(grid_w)} on the grid: {len(grid_w) / len(res.runs):.1f} x fewer)"
            + (f" unbracketed {unb}" if unb else "")
            + " | "
            f"{ef:+.3f} ({zf:+.2f}) | {eb:+.2f} ({zb:+.2f}) against {b_true:.4f} at "
            f"{fit.beta_amplitude_rad or float('nan'):.3f} rad | {fit.delay_steps}"
            f"{' ok' if fit.delay_steps == truth[2] else ' WRONG'} (ln L margin "
            f"{fit.delay_margin:.2f}) | "
            f"{np.median(times):.2f} / {max(times):.2f} (CPU {np.median(cpus):.2f} / "
            f"{max(cpus):.2f})",
            flush=True,
        )
    runs = [r[1] for r in rows]
    print(
        f"runs needed {runs} (median {np.median(runs):g}, most {max(runs)}) against "
        f"{len(grid_w)} on the full grid: {len(grid_w) / max(runs):.1f} to "
        f"{len(grid_w) / min(runs):.1f} x fewer (median {len(grid_w) / np.median(runs):.1f}; "
        f"the aim 10 x: at most {len(grid_w) // 10} runs); all reached the target: "
        f"{all(r[2] for r in rows)}; f_r within 0.3 % and 3 sigma: "
        f"{all(abs(r[3]) < 0.3 and abs(r[4]) < 3 for r in rows)}; beta within 20 % and 3 sigma: "
        f"{all(abs(r[5]) < 20 and abs(r[6]) < 3 for r in rows)}; delays right: "
        f"{all(r[7] == r[0][2] for r in rows)}; wall {time.perf_counter() - t_start:.0f} s, CPU "
        f"{time.process_time() - c_start:.0f} s, load average {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    # the full grid at step 0.01 in wbar over the same region (the seed's outer runs)
    for n, truth in enumerate(TRUTHS[:grid_truths]):
        W, A = grid_w, grid_a
        from rig import RunSpec, run_experiment

        runs = []
        for k, (w, a) in enumerate(zip(W, A, strict=True)):
            from dataclasses import replace

            sim = replace(_sim(truth, 1000 * seed + 97 * n), seed=k)
            o = run_experiment(
                RunSpec(LoopParameters.from_abar(w, a, a_r=A_R), 45.0, 0.03, sim=sim), None
            ).result.final
            runs.append(
                type(
                    "R",
                    (),
                    dict(
                        wbar=w,
                        abar=a,
                        state=o.state,
                        growth_per_s=o.growth_per_s,
                        growth_se_per_s=o.growth_se_per_s,
                        X_rad=o.X_rad,
                    ),
                )
            )
        fit = fit_tongue(_tongue_data(runs), evidence="growth")
        adaptive, reached = rows[n][1], rows[n][2]
        rel = fit.f_r_sigma / fit.f_r
        equal = [k for k, sg in traces[n] if sg <= rel]
        at_target = (
            f"{len(W) / adaptive:.1f} times fewer"
            + (
                f" (a lower bound: the grid never reaches {100 * rel_target:g} %)"
                if rel > rel_target
                else ""
            )
            if reached
            else "not reached by the design"
        )
        print(
            f"full grid {truth}: {len(W)} runs over the design's region, "
            f"sigma(f_r)/f_r {rel * 100:.3f} % (f_r err {(fit.f_r / truth[0] - 1) * 100:+.3f} %)"
            f"; design to {100 * rel_target:g} %: {adaptive} runs, {at_target}; design to the "
            "grid's "
            f"{rel * 100:.3f} %: "
            + (f"{equal[0]} runs, {len(W) / equal[0]:.1f} times fewer" if equal else "never"),
            flush=True,
        )


def tongue_step(n_runs=40) -> None:
    """Time of one inference step (update + choice), warm, against the row-by-row solver.

    Runs at phi0 = 0.03 rad on a band of +-0.05 (step 0.01) about the truth's edges at
    abar 0.25 and 0.4 (truth f_r 1.60 Hz, beta 0.60 1/s, delay 1): a cold step first, then
    three steps each with one run more (warm, the design's path in a campaign). Reference in
    the same run: one `stability.sampled_boundaries` call for the two rows at one parameter
    set (the scalar solver the lanes replace; a Newton iteration needs 19-33 sets).
    """
    from ident import TongueDesign
    from rig import RunSpec, run_experiment
    from stability import LoopParameters, sampled_boundaries

    truth = (1.60, 0.60, 1, 0.0, 0.0)
    e = sampled_boundaries([0.25, 0.4], 0.45, 1.60, 0.035, delay_steps=1, beta_r=0.60)
    pts = []
    for j, a in enumerate((0.25, 0.4)):
        for edge in (e.wbar_low[j], e.wbar_high[j]):
            for off in np.arange(-0.05, 0.0501, 0.01):
                pts.append((edge * 1.60 / 1.57 + off, a))
    rng = np.random.default_rng(4)
    rng.shuffle(pts)
    pts = pts[: n_runs + 3]
    cols = {k: [] for k in ("w", "a", "s", "g", "se", "x")}
    for k, (w, a) in enumerate(pts):
        from dataclasses import replace

        f = run_experiment(
            RunSpec(
                LoopParameters.from_abar(w, a), 45.0, 0.03, sim=replace(_sim(truth, 0), seed=k)
            ),
            None,
        ).result.final
        for key, v in zip(
            cols,
            (w, a, f.state, f.growth_per_s, f.growth_se_per_s, f.X_rad),
            strict=True,
        ):
            cols[key].append(np.nan if v is None else v)
    import os

    t = time.perf_counter()
    design = TongueDesign(0.45, 1.57, 0.035, bracket=1.0)
    t_init = time.perf_counter() - t
    times, cpu = [], []
    for n in range(n_runs, n_runs + 4):
        t, c = time.perf_counter(), time.process_time()
        st = design.step(*(c_[:n] for c_ in list(cols.values())[:5]), X_rad=cols["x"][:n])
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        assert st.phase in ("d-optimal", "delay"), st
    ref = best(lambda: sampled_boundaries([0.25, 0.4], 0.45, 1.6, 0.035, delay_steps=1), n=3)
    print(
        f"inference step on {n_runs} runs (this process's first fit first, every delay from "
        f"no start): cold {times[0]:.2f} s wall / {cpu[0]:.2f} s CPU, warm "
        f"{', '.join(f'{x:.2f}' for x in times[1:])} s wall / "
        f"{', '.join(f'{x:.2f}' for x in cpu[1:])} s CPU (target < 2 s); the design's "
        f"set-up {t_init:.2f} s; one row-by-row sampled_boundaries call (2 rows, 1 set) "
        f"{ref:.3f} s: the cold step costs {times[0] / ref:.1f} such calls, a warm one "
        f"{np.median(times[1:]) / ref:.1f}; load average {os.getloadavg()[0]:.1f} on "
        f"{os.cpu_count()} cores"
    )


def main() -> None:
    import sys

    if "--tongue-step" in sys.argv:
        tongue_step()
        return
    if "--tongue" in sys.argv:
        seed = int(sys.argv[sys.argv.index("--seed") + 1]) if "--seed" in sys.argv else 1
        grid = 0 if "--no-grid" in sys.argv else 1

        def opt(name, default, kind):
            return kind(sys.argv[sys.argv.index(name) + 1]) if name in sys.argv else default

        tongue(
            budget=opt("--budget", 45, int),
            rel_target=opt("--rel-target", 0.002, float),
            seed=seed,
            grid_truths=grid,
            explore="grid" if "--explore-grid" in sys.argv else "bisect",
        )
        return
    for label, rec, target in (
        ("15 s at 35 ms", decay(0.035, 15.0), 1.0),
        ("20 s at 1 kHz", decay(0.001, 20.0), 10.0),
    ):
        t1 = best(lambda rec=rec: calibrate_recording(rec, "linear"))
        ta = best(lambda rec=rec: calibrate_recording(rec, "auto"), n=1)
        print(
            f"{label} ({rec.t_s.size} samples): one model {t1:.2f} s (target < {target:g} s), "
            f"three models (auto) {ta:.2f} s"
        )


if __name__ == "__main__":
    main()
