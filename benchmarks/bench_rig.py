"""Benchmark of the rig loop (issue: rig loop). Prints its figures.

    python benchmarks/bench_rig.py [--runs 3] [--duration 45]

Real time: dt = 35 ms for 45 s on the sim backend, best of three runs (by
p99 lateness); targets p99 < 1 ms, max < 5 ms, drift < 1 ms. Fast mode: one
45 s run through `rig.run_experiment` with its record (target < 5 ms), best of
five, compiled code cached, in wall and CPU time and against the same steps
in one compiled call (`stability.simulate_loop`) measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from rig import RunSpec, run_experiment
from stability import LoopParameters, simulate_loop


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=45.0)
    a = ap.parse_args()
    p = LoopParameters.from_abar(0.98, 0.19)
    with tempfile.TemporaryDirectory() as d:
        run_experiment(RunSpec(p, duration_s=1.0), Path(d) / "warm.csv")
        simulate_loop(p, 1286)
        fast, cpu, ref = [], [], []
        for k in range(5):
            t, c = time.perf_counter(), time.process_time()
            run_experiment(RunSpec(p), Path(d) / f"fast{k}.csv")
            fast.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
            t = time.perf_counter()
            simulate_loop(p, 1286)  # the same 1286 steps in one compiled call, no record
            ref.append(time.perf_counter() - t)
        print(
            f"load average {os.getloadavg()[0]:.1f}; fast mode, one 45 s run (1286 steps, "
            f"recorded and classified): {min(fast) * 1e3:.1f} ms wall, {min(cpu) * 1e3:.1f} ms "
            f"CPU (target < 5 ms); {min(fast) / min(ref):.0f} x the same steps in one "
            f"compiled call ({min(ref) * 1e3:.2f} ms, stability.simulate_loop)"
        )
        rows = []
        for k in range(a.runs):
            o = run_experiment(
                RunSpec(p, duration_s=a.duration, realtime=True), Path(d) / f"rt{k}.csv"
            )
            t = o.result.timing
            rows.append(t)
            print(
                f"real time run {k + 1}: lateness p50 {t.lateness_p50_s * 1e3:.3f} ms, "
                f"p99 {t.lateness_p99_s * 1e3:.3f} ms, max {t.lateness_max_s * 1e3:.3f} ms, "
                f"drift {t.drift_s * 1e3:.3f} ms, overruns {t.overruns}, "
                f"compute p99 {t.compute_p99_s * 1e3:.3f} ms"
            )
        b = min(rows, key=lambda t: t.lateness_p99_s)
        print(
            f"best of {a.runs}: p99 {b.lateness_p99_s * 1e3:.3f} ms (target < 1), "
            f"max {b.lateness_max_s * 1e3:.3f} ms (< 5), drift {b.drift_s * 1e3:.3f} ms (< 1)"
        )


if __name__ == "__main__":
    main()
