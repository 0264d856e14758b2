"""The batch engine: many points of the loop at once, with the very step code.

`advance_batch` runs `stability.loop_lanes` (the loop step, `LANES` points
at a time, stage by stage) and the streaming classifier
(`rig.classify.classifier_update`) for every point, compiled by numba
without fastmath, so each point's samples are bit for bit those of
``interreality run`` on the sim backend (tested). Only the loop state and the
classifier state are kept (STATE_SIZE + PAR_SIZE + classifier floats per
point), never time histories: memory does not grow with the run's length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from stability import LoopParameters, initial_state, loop_lanes, parameter_vector, state_size
from stability.step import PAR_AR, PAR_AV, PAR_OMEGA_V2, STATE_PHI, W_ROWS, W_THETA

from .classify import ClassifierConfig, classifier_init, classifier_result, classifier_update_row

__all__ = ["STATE_CODES", "BatchResult", "advance_batch", "run_points"]

#: int8 codes of the states in datasets (flag_values / flag_meanings)
STATE_CODES = {"dual": 0, "mixed": 1, "undetermined": 2, "runaway": 3}


#: Points stepped together, stage by stage (`stability.loop_lanes`).
LANES = 32


@numba.njit(cache=True, nogil=True)
def _advance_block(xs, ps, cs, i0, i1, n_steps):
    # Points i0..i1-1 stepped as lanes of one loop step: each Runge-Kutta stage is
    # evaluated for all of them before the next, on a copy of their states and
    # parameters as structures of arrays (a row a quantity, a column a point), so
    # that the loops over the lanes vectorise; each point's arithmetic is the one
    # of a single run (one lane), bit for bit.
    m = i1 - i0
    x = np.ascontiguousarray(xs[i0:i1].T)
    p = np.ascontiguousarray(ps[i0:i1].T)
    w = np.empty((W_ROWS, m))
    for _ in range(n_steps):
        loop_lanes(x, p, w)
        for k in range(m):
            classifier_update_row(cs, i0 + k, w[W_THETA, k], x[STATE_PHI, k])
    xs[i0:i1] = x.T


@numba.njit(cache=True, nogil=True)
def _advance(xs, ps, cs, n_steps):
    m = xs.shape[0]
    for b in range((m + LANES - 1) // LANES):
        _advance_block(xs, ps, cs, b * LANES, min(m, (b + 1) * LANES), n_steps)


@numba.njit(cache=True, nogil=True, parallel=True)
def _advance_parallel(xs, ps, cs, n_steps, t):
    # blocks of at most LANES points, as many as a multiple of the t threads, of
    # near-equal size: no thread waits for another's last, partly filled block
    m = xs.shape[0]
    nb = (m + LANES - 1) // LANES
    nb = ((nb + t - 1) // t) * t
    size = (m + nb - 1) // nb
    for b in numba.prange(nb):
        i0 = min(m, b * size)
        i1 = min(m, (b + 1) * size)
        if i1 > i0:
            _advance_block(xs, ps, cs, i0, i1, n_steps)


def advance_batch(xs, ps, cs, n_steps: int, *, parallel: bool = False) -> None:
    """Advance every point ``n_steps`` loop steps, in place.

    Parameters
    ----------
    xs : ndarray, shape (N, STATE_SIZE + delay)
        Loop states.
    ps : ndarray, shape (N, PAR_SIZE)
        Parameter vectors.
    cs : ndarray, shape (N, classify.SIZE)
        Classifier states.
    n_steps : int
    parallel : bool
        Use numba's threads over points.
    """
    if parallel:
        _advance_parallel(xs, ps, cs, int(n_steps), numba.get_num_threads())
    else:
        _advance(xs, ps, cs, int(n_steps))


@dataclass(frozen=True)
class BatchResult:
    """Per-point final state.

    Attributes
    ----------
    X : ndarray, shape (N,)
        max |theta| for t >= 25 s [rad] (NaN if undefined).
    state : ndarray of int8, shape (N,)
        `STATE_CODES` (-1 when undefined).
    growth_per_s, freq_hz, phase_rad : ndarray, shape (N,)
    final_states : ndarray, shape (N, STATE_SIZE + delay)
        Loop states at the end (for continuation).
    """

    X: np.ndarray
    state: np.ndarray
    growth_per_s: np.ndarray
    freq_hz: np.ndarray
    phase_rad: np.ndarray
    final_states: np.ndarray


def run_points(
    base: LoopParameters,
    wbar,
    abar,
    a_r=None,
    *,
    n_steps: int,
    phi0_rad: float = 0.3,
    classifier: ClassifierConfig | None = None,
    states=None,
    parallel: bool = False,
) -> BatchResult:
    """Run the coupled loop at points (wbar_i, abar_i) and classify each.

    Parameters
    ----------
    base : LoopParameters
        beta, f_r, dt, damping, delay, velocity mode for every point.
    wbar, abar : array_like, shape (N,)
    a_r : float or array_like, optional
        Fixed a_r (then a_v = abar^2 / a_r); default a_v = a_r = abar.
    n_steps : int
    phi0_rad : float
        Initial virtual angle when ``states`` is not given [rad].
    classifier : ClassifierConfig, optional
    states : ndarray, shape (N, STATE_SIZE + delay), optional
        Loop states to continue from (copied).
    parallel : bool

    Returns
    -------
    BatchResult
    """
    w = np.atleast_1d(np.asarray(wbar, float))
    a = np.atleast_1d(np.asarray(abar, float))
    n = w.size
    if a_r is None:
        av = ar = a
    else:
        ar = np.broadcast_to(np.asarray(a_r, float), a.shape)
        av = np.where(ar > 0, a * a / np.where(ar > 0, ar, 1.0), 0.0)
    p0 = parameter_vector(base.replace(wbar=1.0, a_v=0.0, a_r=0.0))
    ps = np.repeat(p0[None, :], n, axis=0)
    # the very formula of stability.parameter_vector, (wbar omega_0)^2, so that
    # each point's vector is bit for bit the one a single run builds
    ps[:, PAR_OMEGA_V2] = (w * base.omega0) ** 2
    ps[:, PAR_AV] = av
    ps[:, PAR_AR] = ar
    if states is None:
        xs = np.repeat(initial_state(phi0_rad, base.delay_steps)[None, :], n, axis=0)
    else:
        xs = np.array(states, dtype=float, copy=True)
        assert xs.shape == (n, state_size(base.delay_steps))
    cfg = classifier or ClassifierConfig.for_loop(base.dt_s, base.f_r_hz)
    cs = np.repeat(classifier_init(cfg)[None, :], n, axis=0)
    advance_batch(xs, ps, cs, n_steps, parallel=parallel)
    out = {k: np.full(n, np.nan) for k in ("X", "g", "f", "ph")}
    st = np.full(n, -1, dtype=np.int8)
    for i in range(n):
        r = classifier_result(cs[i], cfg)
        if r.state is not None:
            st[i] = STATE_CODES[r.state]
        for k, v in (("X", r.X_rad), ("g", r.growth_per_s), ("f", r.freq_hz), ("ph", r.phase_rad)):
            if v is not None:
                out[k][i] = v
    return BatchResult(out["X"], st, out["g"], out["f"], out["ph"], xs)
