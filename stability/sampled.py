"""The sampled-data tongue: stability of the actual discrete loop.

For dt > 0 the rig does not integrate eqs. (5)/(6); it runs `loop_step`
every dt. Linearised about rest, one step is a linear map x_{n+1} = M x_n on
the loop state (both pendula, the theta and drive histories, the delay line),
and the rest state is unstable exactly when the spectral radius rho(M)
exceeds 1. M is obtained from the very step code (`loop_jacobian`), so the
theory and the simulation cannot drift apart.

The same M is also assembled as a python-control feedback interconnection of
two discrete-time state-space blocks (virtual: theta -> drive, real: drive ->
theta), each linearised from its own half of the step, as a cross-check.

Many parameter sets at once, and the edges' sensitivities, are
`stability.sampled_many`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np
from scipy.optimize import brentq, minimize_scalar

from .model import ModelParameters
from .paper import PAPER, check_nonnegative, check_positive
from .params import LoopParameters
from .step import (
    PAR_AR,
    PAR_AV,
    PAR_OMEGA_V2,
    STATE_DR1,
    STATE_DR2,
    STATE_PHI,
    STATE_PHID,
    STATE_SIZE,
    STATE_TH,
    STATE_TH1,
    STATE_TH2,
    STATE_THD,
    STATE_THP,
    checked_state_size,
    loop_jacobian,
    loop_jacobian_into,
    parameter_vector,
    real_step,
    virtual_step,
)
from .tongue import TongueBoundary, critical_wbar, edge_reason, tongue_tip

if TYPE_CHECKING:
    import control

__all__ = [
    "loop_matrix",
    "spectral_radius",
    "DiscreteLoop",
    "discrete_loop",
    "SampledTip",
    "sampled_tip",
    "tip_search_range",
    "sampled_critical_abar",
    "sampled_boundaries",
]

_H = 1e-7


def loop_matrix(params: LoopParameters) -> np.ndarray:
    """The exact linearisation M of one loop step about rest.

    Parameters
    ----------
    params : LoopParameters
        dt_s > 0. Only abar matters (not a_v and a_r apart: tested); extra
        damping terms are dropped (no linearisation at rest).

    Returns
    -------
    ndarray, shape (STATE_SIZE + delay, STATE_SIZE + delay)
    """
    p = parameter_vector(params, linear=True)
    return loop_jacobian(p, checked_state_size(params.delay_steps, jacobian=True), _H)


def spectral_radius(params: LoopParameters) -> float:
    """rho(M) of `loop_matrix`: > 1 means the rest state is unstable."""
    return float(np.max(np.abs(np.linalg.eigvals(loop_matrix(params)))))


class _Loop:
    """rho(wbar, abar) for fixed model parameters (beta, f_r, dt, delay, velocity mode)."""

    def __init__(self, model: ModelParameters):
        self.model = model
        self.base = model.at()
        self.p = parameter_vector(self.base, linear=True)
        self.n = checked_state_size(model.delay_steps, jacobian=True)

    @classmethod
    def of(cls, beta, f_r, dt, delay_steps, velocity, beta_r=None) -> _Loop:
        """The loop of the theory's argument list (`ModelParameters.from_rates`)."""
        return cls(ModelParameters.from_rates(beta, f_r, dt, delay_steps, velocity, beta_r))

    def rho(self, wbars, abar):
        w = np.atleast_1d(np.asarray(wbars, dtype=float))
        return _rho_each(self, w, np.full(w.size, float(abar)))

    def g(self, wbar, abar):
        return float(self.rho(wbar, abar)[0]) - 1.0


@dataclass(frozen=True)
class DiscreteLoop:
    """The sampled loop as python-control discrete-time systems.

    Attributes
    ----------
    virtual : control.StateSpace
        theta_n -> drive_n, states (phi, phi', theta_{n-1}, theta_{n-2},
        delay line); has a direct feedthrough.
    real : control.StateSpace
        drive_n -> theta_n, states (theta, theta', drive_{n-1}, drive_{n-2},
        theta_prev); strictly proper.
    closed : control.StateSpace
        Positive-feedback interconnection of the two.
    """

    virtual: control.StateSpace
    real: control.StateSpace
    closed: control.StateSpace

    @property
    def poles(self) -> np.ndarray:
        """Closed-loop poles (complex, in the z plane)."""
        import control

        return control.poles(self.closed)


def _half_jacobian(fun, p, n_state, idx, h=_H):
    """Jacobian of one half-step (states idx and one scalar input)."""
    k = len(idx)
    a = np.zeros((k, k))
    b = np.zeros((k, 1))
    c = np.zeros((1, k))
    d = np.zeros((1, 1))
    for j in range(k + 1):
        out = []
        for sgn in (1.0, -1.0):
            x = np.zeros(n_state)
            u = 0.0
            if j < k:
                x[idx[j]] = sgn * h
            else:
                u = sgn * h
            y = fun(x, p, u)
            out.append((x[idx].copy(), y))
        dx = (out[0][0] - out[1][0]) / (2 * h)
        dy = (out[0][1] - out[1][1]) / (2 * h)
        if j < k:
            a[:, j] = dx
            c[0, j] = dy
        else:
            b[:, 0] = dx
            d[0, 0] = dy
    return a, b, c, d


def discrete_loop(params: LoopParameters) -> DiscreteLoop:
    """Build the two linearised halves of the step as python-control systems.

    Returns
    -------
    DiscreteLoop
    """
    p = parameter_vector(params, linear=True)
    n = checked_state_size(params.delay_steps, jacobian=True)
    dt = params.dt_s
    vidx = [STATE_PHI, STATE_PHID, STATE_TH1, STATE_TH2] + list(range(STATE_SIZE, n))
    ridx = [STATE_TH, STATE_THD, STATE_DR1, STATE_DR2, STATE_THP]

    def vfun(x, p, u):
        return virtual_step(x, p, u)[0]

    def rfun(x, p, u):
        # The real block's output is theta_n = x[TH] before the step.
        y = x[STATE_TH]
        real_step(x, p, u)
        return y

    import control  # imported where used: it costs a second at start-up

    sv = control.ss(*_half_jacobian(vfun, p, n, vidx), dt)
    sr = control.ss(*_half_jacobian(rfun, p, n, ridx), dt)
    closed = control.feedback(sv, sr, sign=1)
    return DiscreteLoop(sv, sr, closed)


@dataclass(frozen=True)
class SampledTip:
    """Tip of the sampled-data tongue.

    Attributes
    ----------
    wbar, abar : float
    """

    wbar: float
    abar: float


def _critical_abar_at(loop: _Loop, wbar, amax=0.999):
    g0 = loop.g(wbar, 0.0)
    if g0 >= 0:
        return 0.0
    if loop.g(wbar, amax) < 0:
        return math.inf
    return brentq(lambda a: loop.g(wbar, a), 0.0, amax, xtol=1e-12, rtol=1e-12)


def sampled_critical_abar(
    wbar,
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    dt=PAPER.dt_s,
    *,
    delay_steps=0,
    velocity="state",
    beta_r=None,
):
    """Critical abar of the sampled loop at given wbar: rho(M) = 1.

    Returns
    -------
    ndarray
        Same shape as ``wbar``; 0 where the loop is unstable even without
        coupling, inf where it stays stable up to abar = 0.999.
    """
    loop = _Loop.of(beta, f_r, dt, delay_steps, velocity, beta_r)
    w = np.atleast_1d(np.asarray(wbar, dtype=float))
    return _critical_abar_grid(loop, w).reshape(np.shape(wbar))


def _critical_abar_grid(loop: _Loop, wbars, amax=0.999, iters=48, prune_after=None):
    """Vectorised bisection in abar for rho(M) = 1 at many wbar at once.

    With ``prune_after`` = k, only the minimum matters: after k steps the
    bisection goes on only at the wbar whose bracket can still hold the
    minimum (its lower end at or below the smallest upper end); the others are
    reported as +inf. The values kept, and so the minimum and its place, are
    bit for bit those of the full bisection.
    """
    w = np.asarray(wbars, dtype=float)
    lo = np.zeros(w.size)
    hi = np.full(w.size, amax)
    out = np.full(w.size, np.nan)
    r0 = _rho_each(loop, w, lo)
    rmax = _rho_each(loop, w, hi)
    out[r0 >= 1.0] = 0.0
    out[rmax < 1.0] = np.inf
    todo = np.isnan(out)
    for it in range(iters):
        if it == prune_after and todo.any():
            best = min(np.min(hi[todo]), np.min(out[~todo], initial=np.inf))
            drop = todo & (lo > best)
            out[drop] = np.inf
            todo &= ~drop
        mid = 0.5 * (lo + hi)
        r = _rho_each(loop, w[todo], mid[todo])
        up = r >= 1.0
        idx = np.nonzero(todo)[0]
        hi[idx[up]] = mid[idx[up]]
        lo[idx[~up]] = mid[idx[~up]]
    out[todo] = 0.5 * (lo[todo] + hi[todo])
    return out


def _rho_each(loop: _Loop, w, a):
    w = np.asarray(w, float)
    m = np.empty((w.size, loop.n, loop.n))
    _matrices_pointwise(loop.p, w, np.asarray(a, float) ** 2, _H, m)
    return np.max(np.abs(np.linalg.eigvals(m)), axis=-1)


@numba.njit(cache=True)
def _matrices_pointwise(p_base, wbars, abar2, h, out):
    n = wbars.size
    p = p_base.copy()
    w2 = p_base[PAR_OMEGA_V2]
    for i in range(n):
        a = math.sqrt(abar2[i])
        p[PAR_OMEGA_V2] = w2 * wbars[i] * wbars[i]
        p[PAR_AV] = a
        p[PAR_AR] = a
        loop_jacobian_into(p, h, out[i])


def _tip(loop: _Loop, wbar_min=0.3, wbar_max=3.0, step=0.02):
    """Minimum of the sampled critical abar over wbar: a scan, then Brent.

    Kept per model and range (`_tip_of`): the report asks the same tongue's tip
    several times, and the answer depends on nothing else.
    """
    return _tip_of(loop.model, float(wbar_min), float(wbar_max), float(step))


@functools.lru_cache(maxsize=64)
def _tip_of(model: ModelParameters, wbar_min: float, wbar_max: float, step: float):
    loop = _Loop(model)
    grid = np.linspace(wbar_min, wbar_max, int(round((wbar_max - wbar_min) / step)) + 1)
    ac = _critical_abar_scan_min(loop, grid)
    if not np.any(np.isfinite(ac)):
        return SampledTip(math.nan, math.inf)
    k = int(np.nanargmin(np.where(np.isfinite(ac), ac, np.nan)))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    res = minimize_scalar(
        lambda w: _critical_abar_at(loop, w),
        bounds=(a, b),
        method="bounded",
        options={"xatol": 1e-9},
    )
    if res.fun <= ac[k]:
        return SampledTip(float(res.x), float(res.fun))
    return SampledTip(float(grid[k]), float(ac[k]))


def _critical_abar_scan_min(loop: _Loop, wbars, amax=0.999, iters=48, coarse=12):
    """`_critical_abar_grid` where it matters for the minimum, +inf elsewhere.

    ``coarse`` bisection steps at every wbar, then to ``iters`` only where the
    minimum can be: about ``coarse / iters`` of the full scan's cost.
    """
    return _critical_abar_grid(loop, wbars, amax, iters, prune_after=coarse)


def tip_search_range(beta=PAPER.beta_per_s, f_r=PAPER.f_r_hz, *, beta_r=None):
    """The wbar range over which a tongue's tip is searched: the tongue's own.

    From 0.3 to 3 times the wbar of the continuous tip (`tongue_tip`), around
    which the sampled tongue lies; 0.3 to 3 when the continuous tongue has no
    tip. Independent of the wbar range of any request's rows, so that ``tip``
    means the tongue's tip whatever rows were asked for.

    Returns
    -------
    (float, float)
    """
    w = tongue_tip(beta, f_r, beta_r=beta_r).wbar
    if not (math.isfinite(w) and w > 0):
        return 0.3, 3.0
    return 0.3 * w, 3.0 * w


def sampled_tip(
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    dt=PAPER.dt_s,
    *,
    delay_steps=0,
    velocity="state",
    beta_r=None,
) -> SampledTip:
    """Tip of the sampled tongue: the minimum over wbar of the critical abar.

    Searched over the tongue's own range (`tip_search_range`): a scan of
    0.02 in wbar, then Brent's method.

    Returns
    -------
    SampledTip
    """
    loop = _Loop.of(beta, f_r, dt, delay_steps, velocity, beta_r)
    return _tip(loop, *tip_search_range(beta, f_r, beta_r=beta_r))


def sampled_boundaries(
    abar,
    beta=PAPER.beta_per_s,
    f_r=PAPER.f_r_hz,
    dt=PAPER.dt_s,
    *,
    delay_steps=0,
    velocity="state",
    beta_r=None,
    wbar_min=0.3,
    wbar_max=3.0,
    xtol=1e-9,
    tip: SampledTip | None = None,
) -> TongueBoundary:
    """Edges of the sampled-data tongue: where rho(M(wbar)) crosses 1.

    For each abar the search starts from the sampled tip (inside the tongue
    for abar above it) and walks outward on a grid of 0.01 in wbar, seeded by
    the continuous edges, to the first crossing on each side, which
    `scipy.optimize.brentq` refines to ``xtol``.

    Parameters
    ----------
    abar : array_like, shape (m,)
    beta, f_r : float
        [1/s], [Hz].
    dt : float
        Loop period [s], > 0.
    delay_steps : int
        Output delay [steps].
    velocity : {"state", "difference"}
        See `LoopParameters`.
    beta_r : float, optional
        Real pendulum's damping [1/s] if it differs.
    wbar_min, wbar_max : float
        Search range.
    xtol : float
        Absolute tolerance on wbar.
    tip : SampledTip, optional
        The tongue's tip (`sampled_tip`), when already computed; rows at or
        below it have no edges ("below_tip"), rows above it whose unstable
        wbar lie outside the range are "beyond_range".

    Returns
    -------
    TongueBoundary
        With ``dt`` and ``delay_steps`` set; "unbounded" is reported when the
        loop is still unstable at wbar_max with abar^2 >= beta_v / beta_r,
        otherwise "beyond_range".
    """
    check_positive("dt", dt)
    check_nonnegative("beta", beta)
    a = np.atleast_1d(np.asarray(abar, dtype=float))
    loop = _Loop.of(beta, f_r, dt, delay_steps, velocity, beta_r)
    cont = critical_wbar(a, beta, f_r, beta_r=beta_r, wbar_min=1e-6, wbar_max=1e6)
    if tip is None:
        tip = _tip(loop, *tip_search_range(beta, f_r, beta_r=beta_r))
    br = beta if beta_r is None else beta_r
    grid = np.linspace(wbar_min, wbar_max, int(round((wbar_max - wbar_min) / 0.01)) + 1)
    lows = np.full(a.shape, np.nan)
    highs = np.full(a.shape, np.nan)
    reasons = []
    for i, ai in enumerate(a):
        if ai <= tip.abar:
            reasons.append("below_tip")
            continue
        centre = min(max(tip.wbar, wbar_min), wbar_max)
        if loop.g(centre, ai) <= 0:
            # Above the tip but the tip's wbar is stable: very close to it.
            centre = float(grid[np.argmax(loop.rho(grid, ai))])
            if loop.g(centre, ai) <= 0:
                # no unstable wbar found in the range: a row just above a tip inside
                # the range (its window narrower than the scan), or a tongue outside it
                inside = wbar_min <= tip.wbar <= wbar_max
                reasons.append("below_tip" if inside else "beyond_range")
                continue
        lo = _walk(loop, ai, centre, wbar_min, cont.wbar_low[i], -1, xtol)
        hi = _walk(loop, ai, centre, wbar_max, cont.wbar_high[i], +1, xtol)
        unbounded = not math.isfinite(hi) and ai * ai >= beta / br if br > 0 else False
        lo_, hi_, reason = edge_reason(
            lo if math.isfinite(lo) else -1.0,
            hi if math.isfinite(hi) else math.inf,
            unbounded,
            False,
            wbar_min,
            wbar_max,
        )
        lows[i], highs[i] = lo_, hi_
        reasons.append(reason)
    return TongueBoundary(a, lows, highs, reasons, float(dt), int(delay_steps), wbar_min, wbar_max)


def _walk(loop: _Loop, a, centre, limit, seed, direction, xtol, step=0.01):
    """First crossing of rho = 1 walking from centre (unstable) to limit."""
    pts = [centre]
    if np.isfinite(seed) and (seed - centre) * direction > 0 and (limit - seed) * direction >= 0:
        # Check near the continuous edge first: the edge is usually close.
        pts += list(np.arange(centre, seed, direction * step)[1:])
        pts += [seed - direction * step, seed, seed + direction * step]
    pts += list(np.arange(pts[-1], limit, direction * step)[1:]) + [limit]
    pts = np.array(
        [p for p in pts if (p - centre) * direction >= 0 and (limit - p) * direction >= 0]
    )
    pts = np.unique(pts)
    if direction < 0:
        pts = pts[::-1]
    r = loop.rho(pts, a) - 1.0
    idx = np.nonzero(r <= 0)[0]
    if idx.size == 0:
        return math.nan
    k = idx[0]
    if k == 0:
        return float(pts[0])
    x0, x1 = pts[k - 1], pts[k]
    return brentq(lambda w: loop.g(w, a), min(x0, x1), max(x0, x1), xtol=xtol)


_MOVED = ("sampled_sensitivities", "SampledEdges", "sampled_edges_many")


def __getattr__(name):
    if name in _MOVED:
        from . import sampled_many

        return getattr(sampled_many, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
