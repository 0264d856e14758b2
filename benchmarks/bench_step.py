"""Where a point-step's time goes, on one core (issue: the sweep engine at the machine's limit).

    python benchmarks/bench_step.py [--repeat N]

Per point-step (one loop step of one point: two pendula, twelve sin/cos
pairs) in compiled code on one thread, CPU time (``time.process_time``, so
that other work on the shared machine counts less than in wall time):

* one sin/cos pair of the step (`stability.sincos`, a loop over 4096 angles
  of a pendulum's range, |x| < 8, as lanes), and the C library's pair in the
  same loop;
* the two Runge-Kutta steps of a point-step (`stability.rk5_lanes`, 32 lanes);
* the whole loop step in one chunk of 32 lanes (`stability.loop_chunk`, the
  batch engine's kernel, the chunk kept from step to step) and through
  `stability.loop_lanes` (lane-major arrays copied into a chunk and back at
  every step);
* the streaming classifier (`rig.classify`): the engine less the loop step,
  and alone on a block's samples, a point at a time (`classifier_update_row`)
  and in lanes (`classifier_update_lanes`);
* the batch engine in all (`rig.advance_batch`, one thread, 256 points of
  the 200 x 200 grid's range, 1286 steps);
* the plain reference kernel (benchmarks/reference_kernel.py, libm, one
  thread), the same points.

Each figure is printed for every repeat with the load average, so that the
spread shows.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reference_kernel  # noqa: E402

from rig import advance_batch, point_inputs  # noqa: E402
from rig.classify import (  # noqa: E402
    ClassifierConfig,
    classifier_init,
    classifier_lanes_shape,
    classifier_to_lanes,
    classifier_update_lanes,
    classifier_update_row,
)
from stability import LoopParameters, loop_chunk, loop_lanes, rk5_lanes, sincos  # noqa: E402
from stability.step import CHUNK_SIZE, PAR_SIZE, STATE_SIZE, W_ROWS, chunk_in  # noqa: E402

STEPS = 1286  # 45 s at 35 ms


@numba.njit(cache=True)
def _sincos_loop(x, s, c, reps):
    for _ in range(reps):
        for i in range(x.size):
            s[i], c[i] = sincos(x[i])


@numba.njit(cache=True)
def _libm_loop(x, s, c, reps):
    for _ in range(reps):
        for i in range(x.size):
            s[i], c[i] = math.sin(x[i]), math.cos(x[i])


@numba.njit(cache=True)
def _rk5_loop(w, reps):
    for _ in range(reps):
        rk5_lanes(w)  # a damped pendulum under a constant forcing: its angle stays bounded


@numba.njit(cache=True)
def _loop_loop(x0, p, w, reps):
    # runs of STEPS from the same start (long runs at rest would reach subnormals)
    for _ in range(reps):
        x = x0.copy()
        for _ in range(STEPS):
            loop_lanes(x, p, w)


@numba.njit(cache=True)
def _chunk_loop(b0, m, reps):
    for _ in range(reps):
        b = b0.copy()
        for _ in range(STEPS):
            loop_chunk(b, m)


@numba.njit(cache=True)
def _classify_rows(th, ph, cs):
    for i in range(th.shape[0]):
        for k in range(th.shape[1]):
            classifier_update_row(cs, k, th[i, k], ph[i, k])


@numba.njit(cache=True)
def _classify_lanes(th, ph, c):
    for i in range(th.shape[0]):
        classifier_update_lanes(c, th[i], ph[i], th.shape[1])


def _cpu(fn):
    t = time.process_time()
    fn()
    return time.process_time() - t


def _samples(base, wbar, abar):
    # theta_n and phi_n of the coupled loop at each point, 45 s (a row a step)
    from stability import STATE_PHI, W_THETA

    ps, xs = point_inputs(base, wbar, abar)
    x, p = np.ascontiguousarray(xs.T), np.ascontiguousarray(ps.T)
    w = np.empty((W_ROWS, wbar.size))
    th, ph = np.empty((STEPS, wbar.size)), np.empty((STEPS, wbar.size))
    for i in range(STEPS):
        loop_lanes(x, p, w)
        th[i], ph[i] = w[W_THETA], x[STATE_PHI]
    return th, ph


def _points(n):
    rng = np.random.default_rng(1)
    return rng.uniform(0.5, 1.7, n), rng.uniform(0.0, 0.4, n)


def measure():
    """ns per point-step of every part (dict)."""
    out = {}
    rng = np.random.default_rng(0)
    x = rng.uniform(-8.0, 8.0, 4096)
    s, c = np.empty_like(x), np.empty_like(x)
    _sincos_loop(x, s, c, 1)
    reps = 500
    out["sincos pair"] = _cpu(lambda: _sincos_loop(x, s, c, reps)) / (reps * x.size) * 1e9
    _libm_loop(x, s, c, 1)
    out["the C library's sin and cos"] = (
        _cpu(lambda: _libm_loop(x, s, c, reps)) / (reps * x.size) * 1e9
    )

    lanes = 32
    w = np.zeros((W_ROWS, lanes))
    w[12] = rng.uniform(-3, 3, lanes)
    w[13] = rng.uniform(-3, 3, lanes)
    w[14] = 0.035
    w[15] = 0.0  # undamped: no velocity decays to subnormals over the repeats
    w[18] = 9.7
    w[19] = rng.uniform(-1, 1, lanes)
    _rk5_loop(w, 1)
    reps = 100_000
    out["rk5 x 2"] = 2 * _cpu(lambda: _rk5_loop(w, reps)) / (reps * lanes) * 1e9

    wbar, abar = _points(256)
    base = LoopParameters()
    ps, xs = point_inputs(base, wbar[:lanes], abar[:lanes])
    xt, pt = np.ascontiguousarray(xs.T), np.ascontiguousarray(ps.T)
    w = np.empty((W_ROWS, lanes))
    _loop_loop(xt, pt, w, 1)
    reps = 20
    out["loop step (loop_lanes)"] = (
        _cpu(lambda: _loop_loop(xt, pt, w, reps)) / (reps * STEPS * lanes) * 1e9
    )
    b = np.zeros(CHUNK_SIZE)
    chunk_in(np.ascontiguousarray(xs), np.ascontiguousarray(ps), 0, lanes, b)
    assert xs.shape[1] == STATE_SIZE and ps.shape[1] == PAR_SIZE
    _chunk_loop(b, lanes, 1)
    out["loop step (loop_chunk)"] = (
        _cpu(lambda: _chunk_loop(b, lanes, reps)) / (reps * STEPS * lanes) * 1e9
    )

    cfg = ClassifierConfig.for_loop(base.dt_s, base.f_r_hz)
    ps, xs = point_inputs(base, wbar, abar)
    cs = np.repeat(classifier_init(cfg)[None, :], wbar.size, axis=0)
    advance_batch(xs[:1].copy(), ps[:1], cs[:1].copy(), 2)
    out["engine"] = _cpu(lambda: advance_batch(xs, ps, cs, STEPS)) / (STEPS * wbar.size) * 1e9
    out["classifier (engine - loop_chunk)"] = out["engine"] - out["loop step (loop_chunk)"]

    # the classifier alone on a block's samples: 32 runs of the grid's range (theta and
    # phi of the coupled loop, 45 s)
    th, ph = _samples(base, wbar[:lanes], abar[:lanes])
    cs0 = np.repeat(classifier_init(cfg)[None, :], lanes, axis=0)
    cs = cs0.copy()
    _classify_rows(th[:2], ph[:2], cs)
    reps = 5
    t = sum(_cpu(lambda: _classify_rows(th, ph, cs0.copy())) for _ in range(reps))
    out["classifier, a point at a time"] = t / (reps * th.size) * 1e9
    c = np.empty(classifier_lanes_shape(lanes))
    classifier_to_lanes(cs0, 0, lanes, c)
    _classify_lanes(th[:2], ph[:2], c.copy())
    t = 0.0
    for _ in range(reps):
        c1 = c.copy()
        t += _cpu(lambda: _classify_lanes(th, ph, c1))  # noqa: B023
    out["classifier in lanes"] = t / (reps * th.size) * 1e9

    numba.set_num_threads(1)
    reference_kernel.reference_X(wbar[:2], abar[:2], 2)
    out["reference kernel"] = (
        _cpu(lambda: reference_kernel.reference_X(wbar, abar, STEPS)) / (STEPS * wbar.size) * 1e9
    )
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    rows = [measure() for _ in range(max(1, args.repeat))]
    print(f"load average {os.getloadavg()[0]:.2f}; ns per point-step, one core, CPU time")
    for k in rows[0]:
        vals = " ".join(f"{r[k]:7.1f}" for r in rows)
        print(f"{k:34s} {vals}")


if __name__ == "__main__":
    main()
