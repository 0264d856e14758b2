"""Benchmark of the sweeps (issue: sweeps; issue: the sweep engine at the machine's limit).

    python benchmarks/bench_sweep.py [--repeat N] [--big]

Every figure is a ratio against the plain reference kernel
(`benchmarks/reference_kernel.py`: numba, parallel over points, the C
library's sin and cos, the step's Cash-Karp scheme) measured in the same
run, on the same 200 x 200 grid of 45 s runs at dt = 35 ms (wbar 0.5..1.7,
abar 0..0.4, 1286 steps a point):

1. the user's command, ``interreality sweep ... --out S.zarr`` (a fresh
   process: start-up, compiled code loaded from numba's cache, the store
   written), and the same in this process through ``rig.sweep(spec, out)``
   and without a store (``rig.sweep(spec)``): the store's share (the median
   of three pairs, with and without, one after the other); and the
   command's fixed start by itself, the same command on a 1 x 1 grid (a
   fresh process: imports, numba's cache loaded, the store made and
   written; one point computed);
2. tracing the edges of 41 rows (abar 0.1..0.5) to 2e-3
   (``interreality sweep --trace``), against the grid's time;
3. a single 45 s fast run through ``rig.run_experiment`` with its record
   (best of 20), against the reference kernel's same 1286 steps of one point;
4. with --big, a 1000 x 1000 grid written to a Zarr store on the numba
   threads: elapsed and peak resident memory (target < 1 GB).

The machine is shared: each figure is printed for every repeat, so that the
spread shows, with the load average, and as wall time and CPU time (user +
sys of this process and its children): CPU time ratios suffer less from
other work on the machine than wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_startup import bytecode_note  # noqa: E402
from reference_kernel import reference_X  # noqa: E402

from rig import RunSpec, SweepSpec, TraceRequest, run_experiment, sweep, trace_edges  # noqa: E402
from stability import LoopParameters  # noqa: E402

CLI = [sys.executable, "-m", "reports.cli"]
GRID = ["--wbar", "0.5:1.7:200", "--abar", "0:0.4:200"]
STEPS = 200 * 200 * 1286


def _time(fn):
    """(wall [s], CPU [s]) of ``fn()``: user + sys of this process and of its children."""
    c0 = resource.getrusage(resource.RUSAGE_SELF)
    k0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    fn()
    wall = time.perf_counter() - t
    c1 = resource.getrusage(resource.RUSAGE_SELF)
    k1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = sum(
        getattr(b, f) - getattr(a, f)
        for a, b in ((c0, c1), (k0, k1))
        for f in ("ru_utime", "ru_stime")
    )
    return wall, cpu


def _ratio(name, got, ref, target, unit="x the reference"):
    """One target line: wall and CPU ratios against the reference of the same run."""
    return (
        f"  {name}: wall {got[0]:.2f} s = {got[0] / ref[0]:.3f} {unit}, CPU {got[1]:.2f} s = "
        f"{got[1] / ref[1]:.3f} (target {target})"
    )


def _fast_run(folder: Path):
    """Best (wall [s], CPU [s]) of 20 recorded 45 s fast runs, and the best wall on /dev/shm."""
    spec = RunSpec(LoopParameters())
    folder.mkdir()
    best = []
    for where in (folder, Path("/dev/shm") if Path("/dev/shm").is_dir() else folder):
        with tempfile.TemporaryDirectory(dir=where) as f:
            got = [
                _time(lambda k=k, f=f: run_experiment(spec, Path(f) / f"{k}.csv"))
                for k in range(20)
            ]
        best.append((min(g[0] for g in got), min(g[1] for g in got)))
    return best[0][0], best[0][1], best[1][0]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--big", action="store_true")
    a = ap.parse_args()
    spec = SweepSpec(np.linspace(0.5, 1.7, 200), np.linspace(0.0, 0.4, 200), LoopParameters())
    w, ab = (x.ravel() for x in np.meshgrid(spec.wbar, spec.abar))
    rows = tuple(np.linspace(0.1, 0.5, 41))
    # warm the compiled caches, and this process's imports of the store's path (xarray,
    # zarr): the in-process figures are the steady cost; the command's start-up is its own
    # figure (the command against rig.sweep with a store)
    reference_X(w[:4], ab[:4], 10)
    tiny = SweepSpec(np.array([1.0, 1.1]), np.array([0.2]), LoopParameters())
    sweep(tiny, workers=2)
    with tempfile.TemporaryDirectory() as warm:
        sweep(tiny, Path(warm) / "warm.zarr", workers=2)
        run_experiment(RunSpec(LoopParameters()), Path(warm) / "warm.csv")
    trace_edges(TraceRequest((0.2,), wbar_min=0.5, wbar_max=1.7))
    print(
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (CPU time, user + "
        "sys, suffers less from other work than wall time)",
        flush=True,
    )
    print(bytecode_note(), flush=True)
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        for k in range(a.repeat):
            tr = _time(lambda: reference_X(w, ab, 1286))
            store = d / f"cli{k}.zarr"
            tc = _time(
                lambda store=store: subprocess.run(
                    [*CLI, "sweep", *GRID, "--out", str(store), "--quiet", "--json"],
                    check=True,
                    capture_output=True,
                )
            )
            shutil.rmtree(store)
            one_pt = d / f"one{k}.zarr"
            tfix = _time(
                lambda one_pt=one_pt: subprocess.run(
                    [*CLI, "sweep", "--wbar", "1", "--abar", "0.2", "--out", str(one_pt)]
                    + ["--quiet", "--json"],
                    check=True,
                    capture_output=True,
                )
            )
            shutil.rmtree(one_pt)
            # the store's share: three pairs without and with a store, one after the other
            # (a share of a few per cent is below a single pair's spread on a shared
            # machine); the median pair's ratio, and the median pair's own times
            pairs = []
            for q in range(3):
                tm = _time(lambda: sweep(spec, workers=2))
                ts = _time(lambda k=k, q=q: sweep(spec, d / f"lib{k}-{q}.zarr", workers=2))
                shutil.rmtree(d / f"lib{k}-{q}.zarr")
                pairs.append((ts[0] / tm[0], tm, ts))
            pairs.sort(key=lambda x: x[0])
            shares = [100 * (r - 1) for r, _, _ in pairs]
            tmem, tst = pairs[1][1], pairs[1][2]
            ttr = _time(lambda: trace_edges(TraceRequest(rows, wbar_min=0.5, wbar_max=1.7)))
            res = trace_edges(TraceRequest(rows, wbar_min=0.5, wbar_max=1.7))
            out = subprocess.run(
                [
                    *CLI,
                    "sweep",
                    "--trace",
                    "--abar",
                    "0.1:0.5:41",
                    "--wbar-min",
                    "0.5",
                    "--wbar-max",
                    "1.7",
                    "--json",
                ],
                check=True,
                capture_output=True,
                text=True,
            )
            tcli_tr = json.loads(out.stdout)["elapsed_s"]
            print(
                f"[{k + 1}] load {os.getloadavg()[0]:.1f}; reference kernel wall {tr[0]:.2f} s "
                f"({STEPS / tr[0] / 1e6:.1f} M point-steps/s), CPU {tr[1]:.2f} s",
                flush=True,
            )
            print(
                _ratio("`interreality sweep --out` (the user's command)", tc, tr, "<= 0.333")
                + f"; {STEPS / tc[0] / 1e6:.1f} M point-steps/s (target >= 40)"
            )
            print(_ratio("the command's fixed start (the command on a 1 x 1 grid)", tfix, tr, "-"))
            print(_ratio("rig.sweep with a store", tst, tr, "-"))
            print(_ratio("rig.sweep without a store", tmem, tr, "-"))
            print(
                f"  the store adds wall {shares[1]:+.1f} % (median of three pairs; "
                f"{shares[0]:+.1f} to {shares[2]:+.1f} %), CPU "
                f"{100 * (tst[1] - tmem[1]) / tmem[1]:+.1f} % (target < 5 %); the command's "
                f"start-up and store creation: wall {tc[0] - tst[0]:+.2f} s, CPU "
                f"{tc[1] - tst[1]:+.2f} s over rig.sweep with a store ("
                f"{(tc[0] - tst[0]) / tr[0]:+.3f} and {(tc[1] - tst[1]) / tr[1]:+.3f} of the "
                "reference kernel's)"
            )
            print(
                _ratio(
                    f"trace of 41 rows ({res.runs} runs)", ttr, tmem, "< 0.1", "of the grid's time"
                )
                + f"; {ttr[0] / tr[0]:.3f} of the reference kernel's wall; "
                f"{tcli_tr:.2f} s inside the command"
            )
            one = _fast_run(d / f"fast{k}")
            tone = _time(lambda: reference_X(w[:1], ab[:1], 1286))
            print(
                f"  one 45 s fast run through rig.run_experiment, its record written (best of "
                f"20): wall {1e3 * one[0]:.1f} ms, CPU {1e3 * one[1]:.1f} ms (target < 5 ms) = "
                f"{one[0] / tone[0]:.2f} x the reference kernel's 1286 steps of one point "
                f"({1e3 * tone[0]:.2f} ms wall); on tmpfs: wall {1e3 * one[2]:.1f} ms"
            )
        if a.big:
            big = SweepSpec(
                np.linspace(0.5, 1.7, 1000), np.linspace(0.0, 0.4, 1000), LoopParameters()
            )
            t = time.perf_counter()
            sweep(big, d / "big.zarr", workers=os.cpu_count() or 1)
            el = time.perf_counter() - t
            me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            print(
                f"1000 x 1000 grid to a Zarr store on numba threads: {el:.0f} s "
                f"({1000 * 1000 * 1286 / el / 1e6:.1f} M/s); peak memory {me:.0f} MB "
                "(target < 1 GB)"
            )


if __name__ == "__main__":
    main()
