"""Benchmark of the sweeps (issue: sweeps). Prints its figures.

    python benchmarks/bench_sweep.py [--big]

1. a 200 x 200 grid of 45 s runs at dt = 35 ms (wbar 0.5..1.6, abar 0..0.4),
   compiled code cached, on 2 worker processes and on numba threads in one
   process: elapsed and point-steps per second (targets: <= 4 s, >= 13 M/s);
2. with --big, a 1000 x 1000 grid written to a Zarr store: peak resident
   memory of the parent and of the largest worker (target < 1 GB);
3. a straightforward per-point implementation with scipy's solve_ivp on
   stability's continuous equations (kept here only) on 8 points, and the
   speed ratio against the batch engine.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from rig import SweepSpec, run_points, sweep
from stability import LoopParameters, nonlinear_rhs


def per_point_solve_ivp(w, a, duration=45.0, dt=0.035):
    """One run by solve_ivp on eqs. (3)/(4) with continuous coupling, sampled every dt."""
    p = LoopParameters.from_abar(w, a)
    t = np.arange(0, duration, dt)
    sol = solve_ivp(
        nonlinear_rhs,
        (0, duration),
        [0.0, 0.0, 0.3, 0.0],
        t_eval=t,
        args=(p,),
        method="RK45",
        rtol=1e-8,
        atol=1e-10,
    )
    th = sol.y[0]
    return float(np.abs(th[t >= 25]).max())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--big", action="store_true")
    a = ap.parse_args()
    spec = SweepSpec(
        np.linspace(0.5, 1.6, 200), np.linspace(0.0, 0.4, 200), LoopParameters(), tile=2000
    )
    steps = 200 * 200 * 1286
    run_points(LoopParameters(), [1.0], [0.2], n_steps=10, parallel=True)  # warm the caches
    sweep(SweepSpec(np.array([1.0, 1.1]), np.array([0.2]), LoopParameters()), workers=2)
    t = time.perf_counter()
    sweep(spec, workers=2, processes=True)
    tw = time.perf_counter() - t
    t = time.perf_counter()
    sweep(spec, workers=2)
    tsw = time.perf_counter() - t
    w, ab = np.meshgrid(spec.wbar, spec.abar)
    t = time.perf_counter()
    run_points(LoopParameters(), w.ravel(), ab.ravel(), n_steps=1286, parallel=True)
    tt = time.perf_counter() - t
    print(
        f"200 x 200 grid of 45 s runs (targets <= 4 s, >= 13 M point-steps/s): sweep on 2 "
        f"threads {tsw:.2f} s ({steps / tsw / 1e6:.1f} M/s), on 2 worker processes "
        f"{tw:.2f} s ({steps / tw / 1e6:.1f} M/s); bare batch engine on 2 threads {tt:.2f} s "
        f"({steps / tt / 1e6:.1f} M/s)"
    )
    pts = [
        (0.98, 0.19),
        (0.72, 0.22),
        (1.2, 0.3),
        (0.9, 0.25),
        (1.1, 0.35),
        (0.8, 0.3),
        (1.0, 0.1),
        (1.3, 0.38),
    ]
    t = time.perf_counter()
    for p in pts:
        per_point_solve_ivp(*p)
    ts = (time.perf_counter() - t) / len(pts)
    per_point_batch = tt / (200 * 200)
    print(
        f"solve_ivp per point: {ts * 1e3:.0f} ms; batch engine per point: "
        f"{per_point_batch * 1e6:.0f} us; ratio {ts / per_point_batch:.0f}"
    )
    if a.big:
        with tempfile.TemporaryDirectory() as d:
            big = SweepSpec(
                np.linspace(0.5, 1.6, 1000),
                np.linspace(0.0, 0.4, 1000),
                LoopParameters(),
                tile=5000,
            )
            t = time.perf_counter()
            sweep(big, Path(d) / "big.zarr", workers=2, processes=True)
            el = time.perf_counter() - t
        me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        ch = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        print(
            f"1000 x 1000 grid: {el:.0f} s; peak memory {me:.0f} MB (parent), "
            f"{ch:.0f} MB (largest worker) (target < 1 GB)"
        )


if __name__ == "__main__":
    main()
