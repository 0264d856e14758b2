"""Benchmark of the calibration (issue: calibration). Prints its figures.

    python benchmarks/bench_ident.py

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


def main() -> None:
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
