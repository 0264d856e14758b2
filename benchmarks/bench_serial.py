"""Benchmark of the serial backend against the device emulator (issue: hardware).

    python benchmarks/bench_serial.py [--runs 3] [--duration 45]

At real speed (dt = 35 ms, 45 s, best of three by p99): lateness of the
device-clocked loop (sample arrival against the device's n dt, in host time);
the host-device round trip (PING/PONG, p50 and p99); and the fastest emulator
speed at which a 20 s (device time) run keeps every deadline (no late reply).
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from rig import RigDescription, RunSpec, SerialBackend, run_experiment
from stability import LoopParameters


def emulator(speed: float):
    p = subprocess.Popen(
        [sys.executable, "-m", "reports.cli", "emulate", "--speed", str(speed)],
        stdout=subprocess.PIPE,
        text=True,
    )
    return p, p.stdout.readline().split()[-1]


def stop(p):
    p.send_signal(signal.SIGTERM)  # SIGINT is ignored in background jobs
    p.wait(5)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=45.0)
    a = ap.parse_args()
    rig = RigDescription()
    params = LoopParameters.from_abar(0.98, 0.19, a_r=rig.a_r)
    with tempfile.TemporaryDirectory() as d:
        proc, port = emulator(1.0)
        try:
            be = SerialBackend(port, rig)
            be.connect()
            rt = np.array([be.ping(k) for k in range(200)])
            be.close()
            print(
                f"round trip host-device (pty): p50 {np.percentile(rt, 50) * 1e3:.3f} ms, "
                f"p99 {np.percentile(rt, 99) * 1e3:.3f} ms"
            )
            best = None
            for k in range(a.runs):
                o = run_experiment(
                    RunSpec(params, duration_s=a.duration, backend=f"serial:{port}", rig=rig),
                    Path(d) / f"rt{k}.csv",
                )
                t = o.result.timing
                print(
                    f"real speed run {k + 1}: lateness p50 {t.lateness_p50_s * 1e3:.3f} ms, "
                    f"p99 {t.lateness_p99_s * 1e3:.3f} ms, max {t.lateness_max_s * 1e3:.3f} ms,"
                    f" drift {t.drift_s * 1e3:.3f} ms, late replies {t.overruns}"
                )
                if best is None or t.lateness_p99_s < best.lateness_p99_s:
                    best = t
            print(
                f"best of {a.runs}: p99 {best.lateness_p99_s * 1e3:.3f} ms (target < 1), "
                f"max {best.lateness_max_s * 1e3:.3f} ms (< 5)"
            )
        finally:
            stop(proc)
        fastest = None
        for speed in (2, 4, 8, 16, 32, 64):
            proc, port = emulator(speed)
            try:
                o = run_experiment(
                    RunSpec(params, duration_s=20.0, backend=f"serial:{port}", rig=rig),
                    Path(d) / f"s{speed}.csv",
                )
                late = o.result.timing.overruns
            except Exception as exc:  # a watchdog or timeout at too high a speed
                late = f"failed ({exc})"
            finally:
                stop(proc)
            print(f"speed {speed}: late replies {late}")
            if late == 0:
                fastest = speed
            else:
                break
        print(f"fastest speed keeping every deadline: {fastest}")


if __name__ == "__main__":
    main()
