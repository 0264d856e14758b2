"""The sampled tongue at many parameter sets at once, and the edges' sensitivities.

`sampled_edges_many` finds the edges of the sampled loop for many (beta,
f_r) sets in one compiled pass: Newton on det(M - e^{i theta} I) = 0 in
(wbar, theta) from a seed, M the loop's Jacobian from the very step code
(`stability.step.loop_jacobian_into`), each set a lane of numba threads,
with a bracketing bisection on rho(M) - 1 where Newton does not converge.
`sampled_sensitivities` gives the edges' derivatives in beta and f_r from
it. One boundary at a time is `stability.sampled`.

Size: the lanes' Newton, its starting guesses, the checks of its roots and
the bracketing fallback for the lanes that fail them are one algorithm,
kept together so that the checks cannot drift from the roots they check.
"""

import math
from dataclasses import dataclass

import numba
import numpy as np

from .model import ModelParameters
from .paper import PAPER, check_positive
from .sampled import _H
from .step import (
    PAR_AR,
    PAR_AV,
    PAR_BETA_R,
    PAR_BETA_V,
    PAR_DELAY,
    PAR_OMEGA_R2,
    PAR_OMEGA_V2,
    STATE_SIZE,
    W_ROWS,
    checked_state_size,
    loop_lanes,
    parameter_vector,
)
from .tongue import TongueBoundary, critical_wbar

__all__ = ["sampled_sensitivities", "SampledEdges", "sampled_edges_many", "spectral_radius_many"]


def sampled_sensitivities(
    boundary: TongueBoundary,
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    *,
    velocity="state",
    rel_step=1e-3,
):
    """Sensitivities of sampled edges to beta and f_r by central differences.

    Parameters
    ----------
    boundary : TongueBoundary
        Sampled edges (its dt and delay are reused).
    beta, f_r : float
        Nominal values [1/s], [Hz].
    velocity : str
        Velocity mode the boundary was computed with.
    rel_step : float
        Relative step of the differences.

    Returns
    -------
    (Sensitivities, Sensitivities)
        For the low and the high edges, as `boundary_band` takes them.
    """
    from .uncertainty import Sensitivities

    hb, hf = rel_step * max(beta, 1e-3), rel_step * f_r
    bs = np.array([beta + hb, max(beta - hb, 0.0), beta, beta])
    fs = np.array([f_r, f_r, f_r + hf, f_r - hf])
    e = sampled_edges_many(
        boundary.abar,
        bs,
        fs,
        boundary.dt,
        delay_steps=boundary.delay_steps,
        velocity=velocity,
        reference=boundary,
        wbar_min=boundary.wbar_min,
        wbar_max=boundary.wbar_max,
    )
    lo_bp, lo_bm, lo_fp, lo_fm = e.wbar_low
    hi_bp, hi_bm, hi_fp, hi_fm = e.wbar_high
    db = (beta + hb) - max(beta - hb, 0.0)
    return (
        Sensitivities(boundary.wbar_low, (lo_bp - lo_bm) / db, (lo_fp - lo_fm) / (2 * hf)),
        Sensitivities(boundary.wbar_high, (hi_bp - hi_bm) / db, (hi_fp - hi_fm) / (2 * hf)),
    )


# ----------------------------------------------------------------------------
# many parameter sets at once


@numba.njit(cache=True, nogil=True)
def _cdet(a):
    """Determinant of a complex square matrix by LU with partial pivoting (a is destroyed)."""
    n = a.shape[0]
    d = 1.0 + 0.0j
    for k in range(n):
        piv = k
        best = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > best:
                best = abs(a[i, k])
                piv = i
        if best == 0.0:
            return 0.0j
        if piv != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[piv, j]
                a[piv, j] = tmp
            d = -d
        d *= a[k, k]
        for i in range(k + 1, n):
            f = a[i, k] / a[k, k]
            for j in range(k + 1, n):
                a[i, j] -= f * a[k, j]
    return d


@numba.njit(cache=True, nogil=True)
def _char_at(m, z, work):
    n = m.shape[0]
    for i in range(n):
        for j in range(n):
            work[i, j] = m[i, j]
        work[i, i] -= z
    return _cdet(work)


@numba.njit(cache=True, nogil=True)
def _jac_block(p, h, m, xs, pr, wk):
    """M = d(loop step)/dx at rest: the n unit perturbations as n lanes of one step.

    The map is odd about rest (no quadratic terms), so G(h e_j) / h = M e_j + O(h^2):
    relative truncation ~1e-14 at h = 1e-7, and no cancellation (every value is O(h)).
    """
    # a point per column (lane i is the perturbation along state i), as loop_lanes takes them:
    # xs (n_state, n), pr (PAR_SIZE, n)
    n = m.shape[0]
    for i in range(n):
        for k in range(pr.shape[0]):
            pr[k, i] = p[k]
        for j in range(n):
            xs[j, i] = 0.0
        xs[i, i] = h
    loop_lanes(xs, pr, wk)
    for i in range(n):
        for j in range(n):
            m[j, i] = xs[j, i] / h


@numba.njit(cache=True, nogil=True)
def _jac_work(ps, n):
    """The work arrays of `_jac_block` for n states: (xs, pr, wk)."""
    return np.empty((n, n)), np.empty((ps.shape[1], n)), np.empty((W_ROWS, n))


@numba.njit(cache=True, nogil=True)
def _newton_edges(ps, om2, w, th, tol, maxit, ok):
    """Newton on det(M(wbar) - exp(i theta) I) = 0 in (wbar, theta), lane by lane.

    ps : (L, PAR_SIZE) parameter vectors (their omega_v^2 is overwritten);
    om2 : (L,) omega_0^2 of the virtual pendulum's nominal frequency;
    w, th : (L,) initial guesses, overwritten by the roots; ok : (L,) bool out.
    """
    n_lanes = ps.shape[0]
    if n_lanes == 0:
        return
    n = int(ps[0, PAR_DELAY]) + STATE_SIZE
    m0 = np.empty((n, n))
    m1 = np.empty((n, n))
    work = np.empty((n, n), dtype=np.complex128)
    xs, pr, wk = _jac_work(ps, n)
    for i in range(n_lanes):
        p = ps[i].copy()
        wi = w[i]
        ti = th[i]
        ok[i] = False
        for _it in range(maxit):
            hw = 1e-6 * max(1.0, abs(wi))
            ht = 1e-6
            p[PAR_OMEGA_V2] = om2[i] * wi * wi
            _jac_block(p, _H, m0, xs, pr, wk)
            p[PAR_OMEGA_V2] = om2[i] * (wi + hw) * (wi + hw)
            _jac_block(p, _H, m1, xs, pr, wk)
            z = complex(math.cos(ti), math.sin(ti))
            zt = complex(math.cos(ti + ht), math.sin(ti + ht))
            f0 = _char_at(m0, z, work)
            fw = (_char_at(m1, z, work) - f0) / hw
            ft = (_char_at(m0, zt, work) - f0) / ht
            a11, a12, a21, a22 = fw.real, ft.real, fw.imag, ft.imag
            det = a11 * a22 - a12 * a21
            if det == 0.0 or not math.isfinite(det):
                break
            dw = -(a22 * f0.real - a12 * f0.imag) / det
            dth = -(-a21 * f0.real + a11 * f0.imag) / det
            if abs(dw) > 0.05:
                dth *= 0.05 / abs(dw)
                dw = math.copysign(0.05, dw)
            if abs(dth) > 0.2:
                dw *= 0.2 / abs(dth)
                dth = math.copysign(0.2, dth)
            wi += dw
            ti += dth
            if not (wi > 0.0):
                break
            if abs(dw) < tol and abs(dth) < 1e-9:
                ok[i] = True
                break
        w[i] = wi
        th[i] = ti


@numba.njit(cache=True, nogil=True)
def _unstable_lanes(ps, om2, w, out):
    """out[i] = rho(M) > 1 at lane i's wbar, without eigenvalues (`_unstable_at`).

    The characteristic polynomial z^n + c_1 z^(n-1) + ... + c_n of M by the
    Faddeev-LeVerrier recursion (M_k = M M_(k-1) + c_(k-1) I, c_k = -tr(M M_k) / k),
    then the Schur-Cohn test: with a the coefficients, k = a_last / a_0 and
    a_i <- a_i - k a_(m-i) (the degree one lower) until one |k| >= 1 (a root
    on or outside the unit circle) or none is left (all inside).
    """
    n_lanes = ps.shape[0]
    if n_lanes == 0:
        return
    n = int(ps[0, PAR_DELAY]) + STATE_SIZE
    m = np.empty((n, n))
    xs, pr, wk = _jac_work(ps, n)
    mk = np.empty((n, n))
    nx = np.empty((n, n))
    c = np.empty(n + 1)
    ri = np.empty(n * n, dtype=np.int64)
    ci = np.empty(n * n, dtype=np.int64)
    vv = np.empty(n * n)
    for q in range(n_lanes):
        p = ps[q].copy()
        p[PAR_OMEGA_V2] = om2[q] * w[q] * w[q]
        _jac_block(p, _H, m, xs, pr, wk)
        # M's nonzeros (the delay line's rows have one each: a third of M is nonzero)
        nnz = 0
        for i in range(n):
            for j in range(n):
                if m[i, j] != 0.0:
                    ri[nnz] = i
                    ci[nnz] = j
                    vv[nnz] = m[i, j]
                    nnz += 1
        mk[:, :] = 0.0
        c[0] = 1.0
        for k in range(1, n + 1):
            nx[:, :] = 0.0
            for e in range(nnz):
                i, l_, v = ri[e], ci[e], vv[e]
                for j in range(n):
                    nx[i, j] += v * mk[l_, j]
            for i in range(n):
                nx[i, i] += c[k - 1]
            tr = 0.0
            for e in range(nnz):
                tr += vv[e] * nx[ci[e], ri[e]]
            c[k] = -tr / k
            mk[:, :] = nx
        size = n + 1
        stable = True
        while size > 1:
            r = c[size - 1] / c[0]
            if not abs(r) < 1.0:
                stable = False
                break
            for i in range((size + 1) // 2):
                x, y = c[i], c[size - 1 - i]
                c[i] = x - r * y
                c[size - 1 - i] = y - r * x
            size -= 1
        out[q] = not stable


def _unstable_at(ps, om2, w):
    """rho(M) > 1 at each lane's wbar: the rest state unstable (bool array).

    The Schur-Cohn test of M's characteristic polynomial (`_unstable_lanes`):
    a fifth of the eigenvalues' time, for every check that needs only the
    side of rho = 1 (the Newton roots' own check and the angle at the start
    take the eigenvalues). On 9000 random lanes of delays 0-2 the polynomial's
    largest root matched the eigenvalues' rho to 3e-13, and the side to every
    lane; tests/test_sampled.py checks it against the eigenvalues.
    """
    out = np.zeros(w.size, dtype=np.bool_)
    _unstable_lanes(ps, om2, np.ascontiguousarray(w, dtype=float), out)
    return out


@numba.njit(cache=True, nogil=True)
def _jacobians_at(ps, om2, w, out):
    n = out.shape[1]
    xs, pr, wk = _jac_work(ps, n)
    for i in range(ps.shape[0]):
        p = ps[i].copy()
        p[PAR_OMEGA_V2] = om2[i] * w[i] * w[i]
        _jac_block(p, _H, out[i], xs, pr, wk)


@dataclass(frozen=True)
class SampledEdges:
    """Edges of the sampled tongue for many parameter sets.

    Attributes
    ----------
    abar : ndarray, shape (m,)
    beta, f_r : ndarray, shape (k,)
        The parameter sets [1/s], [Hz] (beta_r = beta unless given).
    wbar_low, wbar_high : ndarray, shape (k, m)
        Edges; NaN where the set's tongue has no edge at that abar (below
        its tip) or the edge lies outside [wbar_min, wbar_max].
    dt : float
    delay_steps : int
    n_fallback : int
        Edges that Newton did not settle, found by bracketing and bisection.
    """

    abar: np.ndarray
    beta: np.ndarray
    f_r: np.ndarray
    wbar_low: np.ndarray
    wbar_high: np.ndarray
    dt: float
    delay_steps: int
    n_fallback: int


def _walk(ps, om2, centre, direction, limit, step, chunk):
    """(inner, outer) of each lane's walk from ``centre`` by ``step`` to its first stable point.

    The walk visits centre + k step direction, k = 1, 2, ... (the first point
    beyond ``limit`` moved onto it) and stops at the first point of rho <= 1:
    outer is that point (NaN when there is none up to the limit), inner the
    point before it. ``chunk`` points of every lane still walking are
    tested in one batch (`_unstable_at`; none after the limit).
    """
    n = centre.size
    lim = np.broadcast_to(np.asarray(limit, float), (n,))
    inner = centre.astype(float).copy()
    outer = np.full(n, np.nan)
    done = np.zeros(n, dtype=int)  # steps walked
    active = np.ones(n, dtype=bool)
    ks = np.arange(1, chunk + 1)
    while active.any():
        idx = np.nonzero(active)[0]
        w = centre[idx, None] + direction * step * (done[idx, None] + ks[None, :])
        beyond = (w - lim[idx, None]) * direction > 0
        # the first point beyond the limit is the limit; the points after it are not walked
        first_beyond = np.where(beyond.any(axis=1), np.argmax(beyond, axis=1), chunk)
        w = np.where(beyond, lim[idx, None], w)
        walked = ks[None, :] - 1 <= first_beyond[:, None]
        # only the points walked are evaluated (not those after the limit)
        lane = np.repeat(idx, chunk)[walked.ravel()]
        stable = np.zeros(walked.shape, dtype=bool)
        stable[walked] = ~_unstable_at(ps[lane], om2[lane], w[walked])
        hit = stable.any(axis=1)
        k = np.argmax(stable, axis=1)
        rows = np.arange(idx.size)
        outer[idx[hit]] = w[rows[hit], k[hit]]
        prev = np.where(k > 0, w[rows, np.maximum(k - 1, 0)], inner[idx])
        last = w[rows, np.minimum(first_beyond, chunk - 1)]
        inner[idx] = np.where(hit, prev, last)
        active[idx[hit | (first_beyond < chunk)]] = False
        done[idx] += chunk
    return inner, outer


def _bracket_bisect(ps, om2, centre, direction, limit, step=0.01, iters=22, chunk=16, coarse=5):
    """Fallback: walk from ``centre`` (rho > 1) outward to rho <= 1, then bisect.

    A walk by ``coarse`` steps (`_walk`) to the first stable point, then one by
    ``step`` from the point before it to the first stable point there; the
    bracket (last unstable, first stable) is narrowed twice by ``chunk``
    interior points in one batch each (to step / (chunk + 1)^2) and bisected
    ``iters`` times (to about 1e-11 in wbar). A stable gap between two
    unstable bands narrower than ``coarse`` steps (0.05 in wbar) can be
    walked over. Every point is tested by `_unstable_at` (the polynomial's
    Schur-Cohn test, no eigenvalues): with eigenvalues, the lanes of a
    tongue merged with the second band of a latency of 2 samples (no edge up
    to wbar 3, the walk's 30-odd points) took 1-3 s of a design step
    (benchmarks/bench_ident.py, the fifth truth, seed 3).

    Returns NaN where rho stays > 1 up to ``limit``.
    """
    n = centre.size
    ks = np.arange(1, chunk + 1)
    inner, outer = _walk(ps, om2, centre, direction, limit, coarse * step, chunk)
    found = np.isfinite(outer)
    if found.any():
        idx = np.nonzero(found)[0]
        lim = outer[idx]
        i2, o2 = _walk(ps[idx], om2[idx], inner[idx], direction, lim, step, coarse)
        # the fine walk ends at the coarse stable point at the latest
        inner[idx] = i2
        outer[idx] = np.where(np.isfinite(o2), o2, lim)
    found = np.isfinite(outer)
    lo, hi = inner[found], outer[found]
    idx = np.nonzero(found)[0]
    if idx.size:
        fr = ks / (chunk + 1.0)
        for _ in range(2):
            pts = lo[:, None] + (hi - lo)[:, None] * fr[None, :]
            ps_, om_ = np.repeat(ps[idx], chunk, axis=0), np.repeat(om2[idx], chunk)
            st = ~_unstable_at(ps_, om_, pts.ravel()).reshape(idx.size, chunk)
            # the first stable interior point, else the old outer end
            k = np.where(st.any(axis=1), np.argmax(st, axis=1), chunk)
            rows = np.arange(idx.size)
            new_hi = np.where(k < chunk, pts[rows, np.minimum(k, chunk - 1)], hi)
            lo = np.where(k > 0, pts[rows, np.maximum(k - 1, 0)], lo)
            hi = new_hi
        for _ in range(iters):
            midp = 0.5 * (lo + hi)
            up = _unstable_at(ps[idx], om2[idx], midp)
            lo = np.where(up, midp, lo)
            hi = np.where(up, hi, midp)
    res = np.full(n, np.nan)
    res[idx] = 0.5 * (lo + hi)
    return res


def _eig_at(ps, om2, w):
    """Eigenvalues of the loop Jacobian at each lane's wbar (the reduced spectrum)."""
    n = checked_state_size(int(ps[0, PAR_DELAY]), lanes=w.size, jacobian=True)
    m = np.empty((w.size, n, n))
    _jacobians_at(ps, om2, w, m)
    return np.linalg.eigvals(_reduced(m))


def _rho_at(ps, om2, w):
    if w.size == 0:
        return np.empty(0)
    return np.max(np.abs(_eig_at(ps, om2, w)), axis=-1)


def _theta_at(ps, om2, w):
    """Angle in (0, pi] of the dominant multiplier of each lane's M at wbar (Newton's start).

    Near an edge the dominant pair is the one that crosses the unit circle; its
    angle starts Newton on det(M - e^{i theta} I) in the basin of that edge (the
    continuous boundary frequency times dt can be off by a third at a delay of
    2 steps, and Newton then converges to the other edge of the row).
    """
    if w.size == 0:
        return np.empty(0)
    ev = _eig_at(ps, om2, w)
    # the upper half plane's member of each pair; a real dominant root gives 0 or pi
    mag = np.where(ev.imag >= 0, np.abs(ev), -1.0)
    k = np.argmax(mag, axis=-1)
    return np.abs(np.angle(ev[np.arange(w.size), k]))


def _reduced(m: np.ndarray) -> np.ndarray:
    """The same nonzero spectrum on fewer states (exact), for cheaper eigenvalues.

    A state whose column is zero in every matrix is read by nothing: dropping its
    row and column removes one eigenvalue 0. A state whose row equals another's
    (drive_{n-1} = phi_n without delay) is a copy: in y = x_r - x_s it maps to 0,
    so its column is added to the other's and its row and column dropped.
    """
    m = m.copy()
    zero = ~np.any(m, axis=(0, 1))  # columns zero in every matrix
    keep = [j for j in range(m.shape[1]) if not zero[j]]
    # rows equal in every matrix: the pairs equal in the first, checked in all
    same = np.all(m[0][:, None, :] == m[0][None, :, :], axis=2)
    for r_, s_ in zip(*np.nonzero(same), strict=True):
        if r_ != s_ and same[r_, s_]:
            same[r_, s_] = same[s_, r_] = np.array_equal(m[:, r_], m[:, s_])
    for r in list(keep):
        for s_ in keep:
            if s_ != r and same[r, s_]:
                m[:, :, s_] += m[:, :, r]
                keep.remove(r)
                break
    idx = np.array(keep)
    return m[:, idx][:, :, idx]


def sampled_edges_many(
    abar,
    beta,
    f_r,
    dt=PAPER.dt_s,
    *,
    delay_steps=0,
    velocity="state",
    beta_r=None,
    reference: TongueBoundary | None = None,
    wbar_min=0.3,
    wbar_max=3.0,
    tol=1e-9,
) -> SampledEdges:
    """Sampled-data edges (rho(M) = 1) for many (beta, f_r) sets at once.

    Each edge is a root in (wbar, theta) of det(M(wbar) - exp(i theta) I),
    the loop Jacobian M of `loop_matrix` having a multiplier on the unit
    circle; Newton runs over all (set, row, edge) lanes in one compiled loop,
    started from the set's continuous edge shifted by the reference's
    sampled-minus-continuous offset, and theta from the boundary frequency
    times dt. Every root is checked: the spectral radius at the root must be
    1 to 1e-6 (the crossing pair dominates) and the lower edge below the
    upper; a row is taken to have no edges when rho <= 1 midway between the
    two guesses. Lanes that fail the check are found by the scalar bracketing
    search of `sampled_boundaries` (counted in ``n_fallback``).

    Parameters
    ----------
    abar : array_like, shape (m,)
    beta, f_r : array_like, shape (k,)
        Damping [1/s] (> 0) and natural frequency [Hz] of each set.
    dt : float
        Loop period [s], > 0.
    delay_steps : int
        Output delay [steps] (the same for all sets).
    velocity : {"state", "difference"}
    beta_r : array_like, shape (k,), optional
        Real pendulum's damping of each set; default beta.
    reference : TongueBoundary, optional
        Sampled edges at typical parameters for the rows (default: computed at
        the median beta and f_r).
    wbar_min, wbar_max : float
        Range of the edges.
    tol : float
        Newton's tolerance on wbar.

    Returns
    -------
    SampledEdges
    """
    check_positive("dt", dt)
    a = np.atleast_1d(np.asarray(abar, dtype=float))
    b = np.atleast_1d(np.asarray(beta, dtype=float))
    f = np.atleast_1d(np.asarray(f_r, dtype=float))
    b, f = np.broadcast_arrays(b, f)
    br = b if beta_r is None else np.broadcast_to(np.asarray(beta_r, dtype=float), b.shape)
    if np.any(b < 0) or np.any(br < 0) or np.any(f <= 0):
        raise ValueError("beta, f_r: expected beta >= 0 and f_r > 0 in every set")
    k, m = b.size, a.size
    offs = [np.zeros(m), np.zeros(m)]  # no reference: Newton starts at the continuous edges
    if reference is not None:
        ref_c = critical_wbar(
            reference.abar,
            float(np.median(b)),
            float(np.median(f)),
            beta_r=None if beta_r is None else float(np.median(br)),
            wbar_min=1e-6,
            wbar_max=1e6,
        )
        offs = []
        for s, c in ((reference.wbar_low, ref_c.wbar_low), (reference.wbar_high, ref_c.wbar_high)):
            d = s - c
            good = np.isfinite(d)
            offs.append(np.interp(a, reference.abar[good], d[good]) if good.any() else np.zeros(m))
    from .tongue import closed_form_edges

    w0 = 2 * math.pi * f
    clo, chi, below, unb = closed_form_edges(a[None, :], b[:, None], br[:, None], w0[:, None])
    glo = clo + offs[0][None, :]
    ghi = np.where(unb, np.nan, chi + offs[1][None, :])
    # parameter vectors of each set
    p0 = parameter_vector(ModelParameters(1.0, 1.0, dt, delay_steps, velocity).at(), linear=True)
    ps_set = np.tile(p0, (k, 1))
    ps_set[:, PAR_BETA_V] = b
    ps_set[:, PAR_BETA_R] = br
    ps_set[:, PAR_OMEGA_R2] = w0 * w0
    lo = np.full((k, m), np.nan)
    hi = np.full((k, m), np.nan)
    # rows with a tongue: rho > 1 at one of five points between the guesses, the lowest such
    # point the row's inner point (the sampled tongue can lie off the continuous one's middle
    # by more than half its width at large abar, and a second unstable band of the sampled
    # loop with a delay can lie above it, where the continuous upper edge is far)
    kk, jj = np.nonzero(~below & np.isfinite(glo))
    gl, gh = glo[kk, jj], ghi[kk, jj]
    span = np.where(np.isfinite(gh), gh - gl, 0.8)  # unbounded above: up to 0.72 past it
    frac = np.array([0.1, 0.25, 0.5, 0.75, 0.9])
    cand = np.clip(gl[:, None] + span[:, None] * frac[None, :], wbar_min, wbar_max)
    ps = ps_set[kk].copy()
    ps[:, PAR_AV] = a[jj]
    ps[:, PAR_AR] = a[jj]
    om2 = (w0 * w0)[kk]
    mid = cand[:, 0].copy()
    inside = np.zeros(kk.size, dtype=bool)
    todo = np.arange(kk.size)
    for c in range(frac.size):  # the points in turn, each lane until it has one inside
        if todo.size == 0:
            break
        hit = _unstable_at(ps[todo], om2[todo], cand[todo, c])
        mid[todo[hit]] = cand[todo[hit], c]
        inside[todo[hit]] = True
        todo = todo[~hit]
    kk, jj, mid, ps, om2 = kk[inside], jj[inside], mid[inside], ps[inside], om2[inside]
    n_fb = 0
    for edge, guess, out in (("low", glo, lo), ("high", ghi, hi)):
        g = guess[kk, jj]
        sel = np.isfinite(g)
        wl = np.where(sel, g, mid + 0.1)
        # theta: the angle of the dominant multiplier at the guess
        th = _theta_at(ps, om2, wl)
        okv = np.zeros(wl.size, dtype=np.bool_)
        _newton_edges(ps, om2, wl, th, float(tol), 30, okv)
        rho = np.full(wl.size, np.nan)
        if okv.any():
            rho[okv] = _rho_at(ps[okv], om2[okv], wl[okv])
        side = (wl < mid) if edge == "low" else (wl > mid)
        good = okv & sel & side & (np.abs(rho - 1.0) < 1e-6)
        # the row's edge is the crossing nearest its inner point: rho > 1 on the way there
        # (Newton from a far guess can settle on a crossing beyond a second unstable band)
        ig = np.nonzero(good)[0]
        if ig.size:
            fr = np.array([0.25, 0.5, 0.75])
            pts = mid[ig, None] + (wl[ig] - mid[ig])[:, None] * fr[None, :]
            nf = fr.size
            ri = _unstable_at(np.repeat(ps[ig], nf, axis=0), np.repeat(om2[ig], nf), pts.ravel())
            good[ig] = np.all(ri.reshape(-1, nf), axis=1)
        out[kk[good], jj[good]] = wl[good]
        bad = np.nonzero(~good)[0]
        if bad.size:
            n_fb += bad.size
            d = -1.0 if edge == "low" else 1.0
            lim = wbar_min if edge == "low" else wbar_max
            wb = _bracket_bisect(ps[bad], om2[bad], mid[bad], d, lim)
            out[kk[bad], jj[bad]] = wb
    outside = ~((lo >= wbar_min) & (lo <= wbar_max))
    lo[outside] = np.nan
    outside = ~((hi >= wbar_min) & (hi <= wbar_max))
    hi[outside] = np.nan
    return SampledEdges(a, b.copy(), f.copy(), lo, hi, float(dt), int(delay_steps), n_fb)


def spectral_radius_many(
    wbar, abar, beta, f_r, dt=PAPER.dt_s, *, delay_steps=0, velocity="state", beta_r=None
) -> np.ndarray:
    """rho(M) of the loop Jacobian at many points and parameter sets at once.

    The rest state's multipliers per step: ln(rho) / dt is the growth rate
    [1/s] of a small oscillation about rest (> 0 inside the sampled tongue),
    the quantity a run started near rest measures with its envelope.

    Parameters
    ----------
    wbar, abar, beta, f_r : array_like
        Broadcast together to one shape: frequency ratio omega_v / omega_r,
        coupling, damping [1/s] (> 0) and natural frequency [Hz] (> 0).
    dt : float
        Loop period [s].
    delay_steps : int
        Output delay [steps] (the same for all points).
    velocity : {"state", "difference"}
    beta_r : array_like, optional
        The real pendulum's damping [1/s] (default beta), broadcast likewise.

    Returns
    -------
    ndarray
        rho(M) of each point, the broadcast shape.
    """
    ps, om2, w, shape = _point_lanes(wbar, abar, beta, f_r, dt, delay_steps, velocity, beta_r)
    return _rho_at(ps, om2, w).reshape(shape)


def _point_lanes(wbar, abar, beta, f_r, dt, delay_steps, velocity, beta_r):
    """(ps, om2, w, shape): the lanes of `spectral_radius_many`'s points, broadcast and flat."""
    check_positive("dt", dt)
    arrs = [np.asarray(x, dtype=float) for x in (wbar, abar, beta, f_r)]
    arrs.append(arrs[2] if beta_r is None else np.asarray(beta_r, dtype=float))
    w, a, b, f, br = np.broadcast_arrays(*arrs)
    shape = w.shape
    w, a, b, f, br = (np.ascontiguousarray(x, dtype=float).ravel() for x in (w, a, b, f, br))
    if np.any(b < 0) or np.any(br < 0) or np.any(f <= 0):
        raise ValueError("beta, f_r: expected beta >= 0 and f_r > 0 at every point")
    p0 = parameter_vector(ModelParameters(1.0, 1.0, dt, delay_steps, velocity).at(), linear=True)
    ps = np.tile(p0, (w.size, 1))
    w0 = 2 * math.pi * f
    ps[:, PAR_BETA_V] = b
    ps[:, PAR_BETA_R] = br
    ps[:, PAR_OMEGA_R2] = w0 * w0
    ps[:, PAR_AV] = a
    ps[:, PAR_AR] = a
    return ps, w0 * w0, w, shape
