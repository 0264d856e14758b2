"""Benchmarks of the theory (issue: foundation). Prints its figures.

    python benchmarks/bench_theory.py

1. closed-form classification of a 1000 x 1000 (wbar, abar) grid (target < 50 ms);
2. sampled-data boundary at dt = 35 ms for 100 values of abar (target < 2 s);
3. throughput of the compiled loop step, in point-steps per second, on one
   core and on all cores (numba prange over points, the step itself unchanged).

Times are the best of several repeats after a warm-up (compilation is cached
on disk by numba and excluded).
"""

from __future__ import annotations

import os
import time

import numba
import numpy as np

from stability import LoopParameters, classify, initial_state, parameter_vector, sampled_boundaries
from stability.step import loop_step


def best(fn, repeat=5):
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


@numba.njit(cache=True, parallel=True)
def _advance_many(x, p, n_steps):
    for i in numba.prange(x.shape[0]):
        xi = x[i]
        pi = p[i]
        for _ in range(n_steps):
            loop_step(xi, pi)


@numba.njit(cache=True)
def _advance_many_serial(x, p, n_steps):
    for i in range(x.shape[0]):
        xi = x[i]
        pi = p[i]
        for _ in range(n_steps):
            loop_step(xi, pi)


def main() -> None:
    w = np.linspace(0.3, 3.0, 1000)[None, :]
    a = np.linspace(0.0, 0.4, 1000)[:, None]
    t_grid = best(lambda: classify(w, a), repeat=10)
    print(f"closed-form classification, 1000 x 1000 grid: {t_grid * 1e3:.1f} ms (target < 50 ms)")

    abar = np.linspace(0.0, 0.4, 100)
    t_samp = best(lambda: sampled_boundaries(abar, dt=0.035), repeat=3)
    print(f"sampled-data boundary, dt = 35 ms, 100 abar: {t_samp:.2f} s (target < 2 s)")

    n_pts, n_steps = 4000, 1286  # 45 s at 35 ms
    ws = np.linspace(0.5, 1.6, n_pts)
    p = np.stack([parameter_vector(LoopParameters.from_abar(x, 0.3)) for x in ws])
    x0 = np.stack([initial_state(0.3)] * n_pts)

    def run(f):
        x = x0.copy()
        f(x, p, n_steps)

    t1 = best(lambda: run(_advance_many_serial), repeat=3)
    tn = best(lambda: run(_advance_many), repeat=3)
    total = n_pts * n_steps
    print(
        f"compiled loop step, {n_pts} points x {n_steps} steps: "
        f"{total / t1 / 1e6:.1f} M point-steps/s on 1 core, "
        f"{total / tn / 1e6:.1f} M point-steps/s on {numba.get_num_threads()} threads "
        f"({os.cpu_count()} cores)"
    )


if __name__ == "__main__":
    main()
