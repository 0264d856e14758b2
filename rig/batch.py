"""The batch engine: many points of the loop at once, with the very step code.

`advance_batch` runs `stability.loop_lanes` (the loop step, `LANES` points
at a time as lanes) and the streaming classifier
(`rig.classify.classifier_update`) for every point, compiled by numba
without fastmath, so each point's samples are bit for bit those of
``interreality run`` on the sim backend (tested). Only the loop state and the
classifier state are kept (STATE_SIZE + PAR_SIZE + classifier floats per
point), never time histories: memory does not grow with the run's length.

Size: one compiled family over one layout of lanes: the blocks of
`advance_batch`, the refilled pools of `advance_pool` with their stop rules,
and the points' inputs and results, all over the same state, parameter and
classifier arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from stability import (
    CHUNK,
    CHUNK_SIZE,
    DECAY_INFO_SIZE,
    STATE_PHI,
    STATE_SIZE,
    W_ROWS,
    W_THETA,
    LoopParameters,
    checked_state_size,
    chunk_get,
    chunk_in,
    chunk_out,
    chunk_put,
    initial_state,
    loop_chunk,
    loop_lanes,
    parameter_vectors,
    split_couplings,
)
from stability.states import STATE_CODES

from ._batch_results import _CS_LAST_AMP, _CS_RUNAWAY, results_many
from ._decay_bound import continue_linear, stop_decayed
from .classify import (
    LANE_CHUNK,
    ClassifierConfig,
    _growth,
    classifier_from_lanes,
    classifier_init,
    classifier_lanes_shape,
    classifier_to_lanes,
    classifier_update_lanes,
    settle_code,
)
from .classify import SIZE as CLASSIFIER_SIZE

__all__ = [
    "STATE_CODES",
    "STOP_RULES",
    "BatchResult",
    "advance_batch",
    "advance_pool",
    "point_inputs",
    "results_many",
    "run_points",
]


#: Points stepped together as lanes (`stability.loop_chunk`: one chunk).
LANES = CHUNK
assert CHUNK == LANE_CHUNK  # a chunk of the step's lanes is one of the classifier's


@numba.njit(cache=True, nogil=True)
def _advance_block(xs, ps, cs, i0, i1, n_steps):
    # Points i0..i1-1 (at most LANES) stepped as lanes of one loop step: without a
    # delay line the block is one chunk of `stability.loop_chunk` (states, parameters
    # and the step's outputs as rows at fixed distances), copied in and out once; each
    # point's arithmetic is the one of a single run (one lane), bit for bit.
    # The classifier states too (`classifier_update_lanes`).
    m = i1 - i0
    c = np.empty(classifier_lanes_shape(m))
    classifier_to_lanes(cs, i0, i1, c)
    if xs.shape[1] == STATE_SIZE:
        b = np.empty(CHUNK_SIZE)
        chunk_in(xs, ps, i0, m, b)
        th = W_THETA * CHUNK
        ph = STATE_PHI * CHUNK
        for _ in range(n_steps):
            loop_chunk(b, m)
            classifier_update_lanes(c, b[th : th + m], b[ph : ph + m], m)
        chunk_out(b, m, xs, i0)
    else:
        x = np.ascontiguousarray(xs[i0:i1].T)
        p = np.ascontiguousarray(ps[i0:i1].T)
        w = np.empty((W_ROWS, m))
        for _ in range(n_steps):
            loop_lanes(x, p, w)
            classifier_update_lanes(c, w[W_THETA], x[STATE_PHI], m)
        xs[i0:i1] = x.T
    classifier_from_lanes(c, cs, i0, i1)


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


#: Stop rules of `advance_pool` (the hook: a rule is a compiled function of a point's
#: classifier state, dispatched by `_stop`; a new rule is one more function and code).
STOP_RULES = {"cap": 0, "runaway": 1, "decided": 2, "settled": 3, "decayed": 4}


@numba.njit(cache=True, nogil=True)
def _stop_runaway(c, par):
    # over the top (or not finite): the final state is decided, runaway, and stays so
    return c[_CS_RUNAWAY] != 0.0


@numba.njit(cache=True, nogil=True)
def _stop_decided(c, par):
    # decided by the sign of the envelope's growth beyond three standard errors: at
    # rest (below the floor), locked (|g| <= g_tol or <= 3 se), growing (g > 3 se), or
    # runaway; a run still decaying by more than 3 se goes on. par: floor, g_tol.
    if c[_CS_RUNAWAY] != 0.0:
        return True
    amp = c[_CS_LAST_AMP]
    if not amp >= par[0]:
        return True
    g, se, m = _growth(c, par[0])
    if m < 3:
        return False
    return abs(g) <= par[1] or abs(g) <= 3.0 * se or g > 0.0


@numba.njit(cache=True, nogil=True)
def _stop(rule, c, par):
    if rule == 1:
        return _stop_runaway(c, par)
    if rule == 2:
        return _stop_decided(c, par)
    if rule == 3:  # rig.classify.SettleRule; par: floor, g_tol, window_s, rel_change, n_se
        return settle_code(c, par[0], par[2], par[3], par[4]) >= 0
    return False


@numba.njit(cache=True, nogil=True)
def _lane_in(cs, k, c, lane):
    # row k of cs into lane `lane` of the classifier's lane array (rig.classify's
    # layout: chunks of LANE_CHUNK lanes, a slot a run of LANE_CHUNK values)
    j, e = lane // LANE_CHUNK, lane % LANE_CHUNK
    for r in range(CLASSIFIER_SIZE):
        c[j, r * LANE_CHUNK + e] = cs[k, r]


@numba.njit(cache=True, nogil=True)
def _lane_out(c, lane, cs, k):
    j, e = lane // LANE_CHUNK, lane % LANE_CHUNK
    for r in range(CLASSIFIER_SIZE):
        cs[k, r] = c[j, r * LANE_CHUNK + e]


@numba.njit(cache=True, nogil=True)
def _load(x, p, xs, ps, lane, k):
    # point k's state and parameters into lane `lane` of the pool's arrays
    x[:, lane] = xs[k]
    p[:, lane] = ps[k]


@numba.njit(cache=True, nogil=True)
def _pool(xs, ps, cs, queue, n_max, n_min, check_every, rule, par, steps_out, lanes):
    # One pool of `lanes` lanes over the points of `queue`: every lane is refilled
    # with the next pending point as soon as its point stops (its cap n_max, or the
    # stop rule at a checkpoint once n_min steps are done), so no lane idles while
    # points are pending. States and parameters as structures of arrays.
    nq = queue.size
    ns, npar = xs.shape[1], ps.shape[1]
    x = np.zeros((ns, lanes))
    p = np.zeros((npar, lanes))
    w = np.empty((W_ROWS, lanes))
    slot = np.full(lanes, -1, np.int64)
    steps = np.zeros(lanes, np.int64)
    # the "decayed" rule's certificates, one a lane (computed when first needed)
    nc = lanes if rule == 4 else 0
    ms = np.zeros((nc, ns, ns))
    pms = np.zeros((nc, ns, ns))
    info = np.zeros((lanes, DECAY_INFO_SIZE))
    pos = np.zeros((lanes, ns), np.int64)
    # the classifier states in lanes too (rig.classify.classifier_update_lanes), each
    # lane's copied out to its row of cs at a checkpoint and at its end
    c = np.empty(classifier_lanes_shape(lanes))
    # without a delay line the lanes step as chunks of `stability.loop_chunk` (a lane's
    # column of x is brought up to date from its chunk where the pool reads it)
    chunked = ns == STATE_SIZE
    nch = (lanes + CHUNK - 1) // CHUNK if chunked else 0
    bs = np.zeros((nch, CHUNK_SIZE))
    th, ph = W_THETA * CHUNK, STATE_PHI * CHUNK
    q = 0
    active = 0
    for lane in range(lanes):
        if q < nq:
            _load(x, p, xs, ps, lane, queue[q])
            _lane_in(cs, queue[q], c, lane)
            slot[lane] = queue[q]
            q += 1
            active += 1
        elif nq > 0:  # an idle lane steps a copy of a real point
            _load(x, p, xs, ps, lane, queue[0])
            _lane_in(cs, queue[0], c, lane)
        if chunked:
            chunk_put(bs[lane // CHUNK], lane % CHUNK, x[:, lane], p[:, lane])
    while active > 0:
        if chunked:
            for j in range(nch):
                mj = min(CHUNK, lanes - j * CHUNK)
                loop_chunk(bs[j], mj)
                classifier_update_lanes(c[j : j + 1], bs[j, th : th + mj], bs[j, ph : ph + mj], mj)
        else:
            loop_lanes(x, p, w)
            classifier_update_lanes(c, w[W_THETA], x[STATE_PHI], lanes)
        for lane in range(lanes):
            if slot[lane] >= 0:
                steps[lane] += 1
        for lane in range(lanes):
            k = slot[lane]
            if k < 0:
                continue
            s = steps[lane]
            done = s >= n_max[k]
            check = not done and s >= n_min[k] and s % check_every == 0
            if done or check:
                _lane_out(c, lane, cs, k)
                if chunked:
                    chunk_get(bs[lane // CHUNK], lane % CHUNK, x[:, lane])
            if check:
                if rule == 4:
                    done = stop_decayed(
                        cs[k],
                        x[:, lane],
                        p[:, lane],
                        ms[lane],
                        pms[lane],
                        info[lane],
                        pos[lane],
                        n_max[k],
                        par,
                    )
                    if done:  # on in the linearised loop, out of the lanes
                        xl = x[:, lane].copy()
                        nr = int(info[lane, 5])
                        continue_linear(ms[lane], xl, cs, k, n_max[k] - s, pos[lane], nr)
                        x[:, lane] = xl
                else:
                    done = _stop(rule, cs[k], par)
            if done:
                xs[k] = x[:, lane]
                steps_out[k] = s
                if q < nq:
                    _load(x, p, xs, ps, lane, queue[q])
                    _lane_in(cs, queue[q], c, lane)
                    if chunked:
                        chunk_put(bs[lane // CHUNK], lane % CHUNK, x[:, lane], p[:, lane])
                    slot[lane] = queue[q]
                    q += 1
                    steps[lane] = 0
                    info[lane, 0] = 0.0
                else:
                    slot[lane] = -1
                    active -= 1


@numba.njit(cache=True, nogil=True, parallel=True)
def _pools(xs, ps, cs, n_max, n_min, check_every, rule, par, steps_out, lanes, t):
    # t pools, one a thread, each over every t-th point (longest runs first)
    order = np.argsort(-n_max, kind="mergesort")
    for j in numba.prange(t):
        _pool(xs, ps, cs, order[j::t], n_max, n_min, check_every, rule, par, steps_out, lanes)


def advance_pool(
    xs,
    ps,
    cs,
    n_max,
    *,
    rule: str = "cap",
    n_min=None,
    check_every: int = 1,
    params=(1e-3, 1e-3, 10.0 / 1.57, 0.01, 3.0, 1e-9),
    lanes: int = LANES,
    parallel: bool = False,
) -> np.ndarray:
    """Advance points of different lengths in lanes refilled as points stop, in place.

    Runs of different lengths in one engine: each point runs at most
    ``n_max[i]`` steps, and stops earlier when the stop rule says so at a
    checkpoint (every ``check_every`` steps, once ``n_min[i]`` are done); its
    lane is then given the next pending point, so that no lane idles while
    points wait. Each point's arithmetic is that of a single run, bit for
    bit: a point that runs to its cap ends in the state `advance_batch` gives.

    Parameters
    ----------
    xs, ps, cs : ndarray
        Loop states (N, STATE_SIZE + delay), parameter vectors (N, PAR_SIZE)
        and classifier states (N, classify.SIZE), updated in place.
    n_max : array_like of int, shape (N,)
        Cap of each point's run [steps].
    rule : {"cap", "runaway", "decided", "settled"}
        `STOP_RULES`: "cap" runs every point to its cap; "runaway" stops a
        point once it has gone over the top (its final state decided: the
        classifier's runaway flag is sticky); "decided" stops a point whose
        envelope is at rest, locked or growing beyond three standard errors
        (the rule of `rig.trace`), so that only runs still decaying go on;
        "settled" stops a point when `rig.classify.settle_code` says it has
        settled (the dynamics issue's `SettleRule`); "decayed" takes a point
        out of the lanes once every future |theta| is proven below the
        amplitude floor and below X + x_tol (`stability.decay_bound`: a Lyapunov
        function of the linearised loop, the nonlinear remainder bounded),
        and runs it on to its cap in the linearised loop (a 7 x 7 matrix a
        step instead of the Runge-Kutta step), whose samples give the
        envelope blocks and so the growth rate: the state is "dual" as in the
        full run, X within x_tol of it (equal when the bound is below X) and
        the growth rate the full run's to rounding (measured).
    n_min : array_like of int, optional
        Steps before the rule is consulted (default: none).
    check_every : int
        Steps between checkpoints.
    params : sequence of float
        Amplitude floor [rad] and growth tolerance [1/s] (the "decided"
        rule), then window [s], relative change and standard errors of the
        "settled" rule (`SettleRule`: periods / f_r, rel_change, n_se), then
        x_tol [rad] of the "decayed" rule.
    lanes : int
        Lanes of each pool (one pool a thread).
    parallel : bool
        One pool on each of numba's threads.

    Returns
    -------
    ndarray of int, shape (N,)
        Steps each point ran.
    """
    if rule not in STOP_RULES:
        raise ValueError(f"rule: expected one of {sorted(STOP_RULES)}, found {rule!r}")
    given = np.asarray(params, float).ravel()
    if given.size > 6:
        raise ValueError(f"params: expected at most 6 numbers, found {given.size}")
    par = np.array([1e-3, 1e-3, 10.0 / 1.57, 0.01, 3.0, 1e-9])  # the defaults ...
    par[: given.size] = given  # ... where not given
    n = xs.shape[0]
    cap = np.ascontiguousarray(np.broadcast_to(np.asarray(n_max, np.int64), (n,)))
    lo = np.zeros(n, np.int64) if n_min is None else np.asarray(n_min, np.int64)
    lo = np.ascontiguousarray(np.broadcast_to(lo, (n,)))
    steps = np.zeros(n, np.int64)
    t = numba.get_num_threads() if parallel else 1
    t = max(1, min(t, n))
    _pools(
        xs,
        ps,
        cs,
        cap,
        lo,
        max(1, int(check_every)),
        STOP_RULES[rule],
        par,
        steps,
        int(lanes),
        t,
    )
    return steps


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
        # blocks handed out one at a time as threads come free (numba's dynamic
        # chunks): a thread held up by another process, or by the store's writer
        # thread, delays the sweep by at most one block, not by half its points
        with numba.parallel_chunksize(1):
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
        Loop states at the end (for continuation; with the "decayed" rule, a
        point that left the lanes ends in the linearised loop's state).
    steps : ndarray of int, shape (N,)
        Steps of the loop step each point ran (its n_steps unless a stop rule
        stopped it; "decayed" runs the rest in the linearised loop).
    """

    X: np.ndarray
    state: np.ndarray
    growth_per_s: np.ndarray
    freq_hz: np.ndarray
    phase_rad: np.ndarray
    final_states: np.ndarray
    steps: np.ndarray | None = None


def point_inputs(base: LoopParameters, wbar, abar, a_r=None, phi0_rad=0.3, states=None):
    """Parameter vectors and initial loop states of a batch of points, one row a point.

    Each row is bit for bit what a single run of the point builds
    (`stability.parameter_vectors`, and a_v, a_r by the CLI.md split of
    `stability.split_couplings`).

    Parameters
    ----------
    base : LoopParameters
        Everything but wbar, a_v and a_r.
    wbar, abar : array_like, shape (N,)
    a_r : float or array_like, optional
        Fixed a_r (a_v = abar^2 / a_r); default a_v = a_r = abar. The rule of
        `stability.split_couplings`: an a_r of 0 is refused where abar > 0.
    phi0_rad : float
        Initial virtual angle when ``states`` is not given [rad].
    states : array_like, shape (N, STATE_SIZE + delay), optional
        Loop states to continue from (copied).

    Returns
    -------
    (ndarray, ndarray)
        ``ps`` (N, PAR_SIZE) and ``xs`` (N, STATE_SIZE + delay).
    """
    w = np.atleast_1d(np.asarray(wbar, float))
    sizes = (w.size, np.size(abar))
    if sizes[0] != sizes[1] and 1 not in sizes:
        raise ValueError(
            f"wbar, abar: expected one value per point (or one for all), found {sizes[0]} and "
            f"{sizes[1]} values"
        )
    n = int(np.broadcast_shapes(sizes[:1], sizes[1:])[0])
    w = np.broadcast_to(w.ravel(), (n,))
    av, ar = split_couplings(abar, a_r)
    ps = parameter_vectors(base, w, av, ar)
    size = checked_state_size(base.delay_steps, n)  # n lanes, checked before allocated
    if states is None:
        xs = np.repeat(initial_state(phi0_rad, base.delay_steps)[None, :], n, axis=0)
    else:
        xs = np.array(states, dtype=float, copy=True)
        if xs.shape != (n, size):
            raise ValueError(f"states: expected shape ({n}, {size}), found {xs.shape}")
    return ps, xs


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
    stop_rule: str | None = None,
    check_every: int | None = None,
    min_steps=None,
    settle=None,
    x_tol_rad: float = 1e-9,
) -> BatchResult:
    """Run the coupled loop at points (wbar_i, abar_i) and classify each.

    Parameters
    ----------
    base : LoopParameters
        beta, f_r, dt, damping, delay, velocity mode for every point.
    wbar, abar : array_like, shape (N,)
    a_r : float or array_like, optional
        Fixed a_r (then a_v = abar^2 / a_r); default a_v = a_r = abar.
    n_steps : int or array_like of int
        Steps of each point's run (with ``stop_rule``: its cap).
    phi0_rad : float
        Initial virtual angle when ``states`` is not given [rad].
    classifier : ClassifierConfig, optional
    states : ndarray, shape (N, STATE_SIZE + delay), optional
        Loop states to continue from (copied).
    parallel : bool
    stop_rule : str, optional
        Run the points in refilled lanes (`advance_pool`) with this rule of
        `STOP_RULES` ("cap", "runaway", "decided", "settled", "decayed"); also used
        whenever the points' n_steps differ.
    check_every : int, optional
        Steps between the rule's checkpoints (default: one envelope block).
    min_steps : int or array_like of int, optional
        Steps before the rule is consulted (default: the classifier's need,
        t_from + 3 envelope blocks).
    settle : SettleRule, optional
        The "settled" rule's settings (default `rig.classify.SettleRule()`).
    x_tol_rad : float
        The "decayed" rule's tolerance on X [rad]: a point leaves the lanes
        only once the rest of its run provably adds less than this to X.

    Returns
    -------
    BatchResult
    """
    ps, xs = point_inputs(base, wbar, abar, a_r, phi0_rad, states)
    n = ps.shape[0]
    cfg = classifier or ClassifierConfig.for_loop(base.dt_s, base.f_r_hz)
    cs = np.repeat(classifier_init(cfg)[None, :], n, axis=0)
    steps_in = np.asarray(n_steps, float)
    if not ((steps_in >= 0) & (steps_in == np.round(steps_in)) & (steps_in < 2**62)).all():
        raise ValueError(f"n_steps: expected whole numbers >= 0, found {n_steps!r}")
    counts = np.broadcast_to(steps_in.astype(np.int64), (n,))
    if stop_rule is None and counts.size and (counts == counts[0]).all():
        advance_batch(xs, ps, cs, int(counts[0]) if n else 0, parallel=parallel)
        steps = np.array(counts)
    else:
        from .classify import SettleRule

        settle = settle or SettleRule()
        block = int(cs[0, 3]) if n else 1  # rig.classify's block length [steps]
        need = int(round(cfg.t_from_s / cfg.dt_s)) + 3 * block
        steps = advance_pool(
            xs,
            ps,
            cs,
            counts,
            rule=stop_rule or "cap",
            n_min=need if min_steps is None else min_steps,
            check_every=block if check_every is None else check_every,
            params=(
                cfg.floor_rad,
                cfg.g_tol_per_s,
                settle.periods / base.f_r_hz,
                settle.rel_change,
                settle.n_se,
                x_tol_rad,
            ),
            parallel=parallel,
        )
    X, st, g, f, ph = results_many(cs, cfg)
    return BatchResult(X, st, g, f, ph, xs, steps)
