"""The runs of each row of an adaptive campaign: its edges' brackets, the widening of its seeds,
the points whose outcome is already known.

On a row abar_j the tongue is one interval in wbar (the sampled-data edges
of `stability.sampled_edges_many`: rho(M) > 1 between wbar_low and
wbar_high). Given the runs' sides (inside or not, as the likelihood takes
them, `ident.tongue_model`), each edge of a row is *bracketed* when a settled
run inside lies next to a settled run outside on that side of the row:

    low edge:   the highest run outside below the lowest run inside,
    high edge:  the lowest run outside above the highest run inside.

A row whose outermost run on one side is inside has that edge unbracketed:
the next run of that side lies further out (`widen_point`), by steps that
grow geometrically (step0 g^k for the k-th widening run of that side),
clipped to the physically allowed range of wbar (omega_v > 0 and at most the
edges' search range); a row that reaches the end of the range inside has an
edge beyond it (said, not guessed).

A run is *settled* when its side is certain: a label of the likelihood
(dual, runaway, a saturated mixed run) or a growth rate at least ``z`` SE
from zero (an undetermined run of rate near zero says neither side).

Reference: V. Gintautas and A. W. Hubler, Phys. Rev. E 75, 057201 (2007),
eqs. (1)-(3) (the tongue of the coupled pendula).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stability.sampled_many import sampled_edges_many

from .tongue_data import TongueData
from .tongue_model import _by_growth, _evidence_arrays, _saturated, _sides

__all__ = [
    "RowEdges",
    "design_brackets",
    "edges_measured",
    "known_points",
    "row_edges",
    "run_sides",
    "seed_points",
    "widen_point",
]


@dataclass(frozen=True)
class RowEdges:
    """The brackets of one row's two edges (`row_edges`).

    Attributes
    ----------
    abar : float
        The row's nominal coupling.
    low, high : (float, float) or None
        The bracket (w_outside, w_inside) of the low and high edge [nominal
        wbar]; None when that edge is not bracketed.
    w_min, w_max : float
        The row's lowest and highest run (NaN without runs).
    has_inside : bool
        A settled run inside exists on the row.
    core : float
        The row's core: its settled run inside nearest the centre [nominal
        wbar] (NaN without one).
    """

    abar: float
    low: tuple | None
    high: tuple | None
    w_min: float
    w_max: float
    has_inside: bool
    core: float = math.nan

    def widths(self) -> list:
        """Widths of the row's brackets [wbar] (only those that exist)."""
        return [abs(b[1] - b[0]) for b in (self.low, self.high) if b is not None]


def row_edges(wbar, abar, inside, settled, rows, centre=None) -> list:
    """The brackets of each row's edges from settled runs (module docstring).

    The tongue is one interval on a row: its edges are found from its core,
    the settled run inside nearest the row's centre, outwards. The high
    edge's bracket is the first settled run outside above the core and the
    last run inside below that one; the low edge's likewise. Runs inside
    beyond a settled run outside belong to no edge of the interval: another
    instability of the loop (with a latency of 2 samples a second band
    opens above wbar 2.2 at abar 0.4, f_r 1.59 Hz, beta 0.3 1/s, whose runs
    grow) or a label the noise has made.

    Parameters
    ----------
    wbar, abar : array_like, shape (n,)
        The runs' nominal points.
    inside, settled : array_like of bool, shape (n,)
        Each run's side and whether it is certain.
    rows : array_like, shape (m,)
        The rows' nominal couplings.
    centre : array_like, shape (m,), optional
        Each row's centre [nominal wbar] (the design's middle seed run).
        Default (or NaN): the median of the row's settled runs inside.

    Returns
    -------
    list of RowEdges, one per row.
    """
    w = np.asarray(wbar, float)
    a = np.asarray(abar, float)
    ins = np.asarray(inside, bool)
    ok = np.asarray(settled, bool)
    rows = np.atleast_1d(np.asarray(rows, float))
    mid = None if centre is None else np.broadcast_to(np.asarray(centre, float), rows.shape)
    out = []
    for j, r in enumerate(rows):
        on = np.isclose(a, r, rtol=0, atol=1e-9)
        wr = w[on]
        w_min = float(wr.min()) if wr.size else math.nan
        w_max = float(wr.max()) if wr.size else math.nan
        wi = w[on & ok & ins]
        wo = w[on & ok & ~ins]
        if wi.size == 0:
            out.append(RowEdges(float(r), None, None, w_min, w_max, False))
            continue
        c = float(mid[j]) if mid is not None and np.isfinite(mid[j]) else float(np.median(wi))
        core = wi[np.argmin(np.abs(wi - c))]
        below = wo[wo < core]
        above = wo[wo > core]
        low = high = None
        if below.size:
            o = below.max()
            low = (float(o), float(wi[wi > o].min()))
        if above.size:
            o = above.min()
            high = (float(o), float(wi[wi < o].max()))
        out.append(RowEdges(float(r), low, high, w_min, w_max, True, float(core)))
    return out


def widen_point(
    row: RowEdges,
    side: str,
    seed_w: float,
    n_out: int,
    *,
    step0=0.05,
    growth=2.0,
    w_lo=0.05,
    w_hi=3.0,
):
    """The next run further out on a row whose outermost run of ``side`` is inside.

    Parameters
    ----------
    row : RowEdges
    side : {"low", "high"}
    seed_w : float
        The seed run of that side [nominal wbar].
    n_out : int
        Runs of the row already beyond the seed on that side (the widening
        runs made: the k of step0 growth^k).
    step0, growth : float
        The first step [wbar] and its growth factor.
    w_lo, w_hi : float
        The allowed range of nominal wbar.

    Returns
    -------
    float or None
        The next wbar, or None when the row's outermost run is at the end
        of the range (the edge lies beyond it).
    """
    step = step0 * growth ** max(int(n_out), 0)
    if side == "low":
        edge = min(row.w_min, seed_w)
        if edge <= w_lo * (1 + 1e-9):
            return None
        return max(edge - step, w_lo)
    edge = max(row.w_max, seed_w)
    if edge >= w_hi * (1 - 1e-9):
        return None
    return min(edge + step, w_hi)


def known_points(
    cw, ca, wbar, abar, inside, settled, gap=0.002, intervals=True, centre=None
) -> np.ndarray:
    """Mask of the candidates whose outcome the runs already tell.

    A candidate is known when a run of its row lies within ``gap`` of it in
    wbar (a repeat), or when it lies between the inside runs of the row's
    brackets (`row_edges`; the row's core where an edge is not bracketed:
    runs inside beyond the core on that side may belong to another band of
    instability, and the edge may lie between them) (inside: the tongue is
    one interval on a row, and
    deeper inside a run saturates and tells only its label), or beyond the
    row's outermost settled run outside of a bracket (outside, further from
    the edge than a run already outside).

    Parameters
    ----------
    cw, ca : array_like, shape (c,)
        The candidates' nominal points.
    wbar, abar, inside, settled : array_like, shape (n,)
        The runs (`row_edges`).
    gap : float
        The least distance in wbar from a run for a candidate to count as new.
    intervals : bool
        Apply the interval rules too (False: repeats only).
    centre : dict, optional
        The rows' centres (`row_edges`): nominal wbar by the row's abar rounded
        to 9 decimals.

    Returns
    -------
    ndarray of bool, shape (c,)
    """
    cw = np.atleast_1d(np.asarray(cw, float))
    ca = np.atleast_1d(np.asarray(ca, float))
    w = np.asarray(wbar, float)
    a = np.asarray(abar, float)
    known = np.zeros(cw.size, bool)
    if w.size == 0:
        return known
    same = np.isclose(ca[:, None], a[None, :], rtol=0, atol=1e-9)
    known |= np.any(same & (np.abs(cw[:, None] - w[None, :]) < gap), axis=1)
    if not intervals:
        return known
    rows = np.unique(ca)
    mids = [(centre or {}).get(round(float(r), 9), math.nan) for r in rows]
    for e in row_edges(w, a, inside, settled, rows, mids):
        on = np.isclose(ca, e.abar, rtol=0, atol=1e-9)
        if not e.has_inside:
            continue
        lo_in = e.low[1] if e.low else e.core
        hi_in = e.high[1] if e.high else e.core
        known |= on & (cw > lo_in + gap) & (cw < hi_in - gap)
        if e.low:
            known |= on & (cw < e.low[0] - gap)
        if e.high:
            known |= on & (cw > e.high[0] + gap)
    return known


def run_sides(data: TongueData, evidence: str, z: float = 2.0):
    """Each run's side (as the likelihood takes it) and whether it is settled.

    Parameters
    ----------
    data : TongueData
    evidence : {"labels", "growth"}
        As in `ident.fit_tongue`.
    z : float
        A run that enters by its growth rate (or an undetermined one) is
        settled when its rate is at least z SE from zero; a label always is.

    Returns
    -------
    inside, settled : ndarray of bool, shape (n,)
    """
    inside = _sides(data, evidence)
    st, g, se, x = _evidence_arrays(data, None, evidence)
    by_g = _by_growth(st, g, se, evidence, x, _saturated(data)) | (st == "undetermined")
    sure = np.abs(np.nan_to_num(g)) >= z * np.nan_to_num(se, nan=np.inf)
    return inside, ~by_g | sure


def design_brackets(data: TongueData, rows, seed, inside, settled, widen_step=0.05):
    """The rows' brackets, their unbracketed edges and a widening run.

    Parameters
    ----------
    data : TongueData
    rows : ndarray, shape (m,)
        The design's rows.
    seed : list of (wbar, abar)
        Its seed runs, three a row (low, middle, high).
    inside, settled : ndarray of bool
        `run_sides` of the runs.
    widen_step : float
        `widen_point`'s first step [wbar].

    Returns
    -------
    br : list of (w_a, w_b, abar, bracketed, width)
        Per bracketed edge the largest gap (w_a, w_b) between runs within its
        bracket of settled runs and the bracket's width; a row with no
        settled run inside gives its widest gap (bracketed False, width 0).
    unbracketed : list of (abar, side)
    widen : (wbar, abar) or None
        The first row's run further out, when one is needed and allowed.
    """
    out, unb, widen = [], [], None
    centre = [seed[3 * j + 1][0] for j in range(len(rows))]
    for j, r in enumerate(row_edges(data.wbar, data.abar, inside, settled, rows, centre)):
        wr = np.sort(data.wbar[np.isclose(data.abar, r.abar, rtol=0, atol=1e-9)])
        if not r.has_inside:
            unb += [(r.abar, "low"), (r.abar, "high")]
            if wr.size >= 2:
                k = int(np.argmax(np.diff(wr)))
                out.append((float(wr[k]), float(wr[k + 1]), r.abar, False, 0.0))
            continue
        for side, b in (("low", r.low), ("high", r.high)):
            if b is None:
                unb.append((r.abar, side))
                seed_w = seed[3 * j + (0 if side == "low" else 2)][0]
                beyond = wr < seed_w - 1e-9 if side == "low" else wr > seed_w + 1e-9
                p = widen_point(r, side, seed_w, int(beyond.sum()), step0=widen_step, w_hi=3.0)
                if widen is None and p is not None:
                    widen = (p, r.abar)
                continue
            lo, hi = sorted(b)
            inner = wr[(wr >= lo - 1e-12) & (wr <= hi + 1e-12)]
            k = int(np.argmax(np.diff(inner)))
            out.append((float(inner[k]), float(inner[k + 1]), r.abar, True, hi - lo))
    return out, unb, widen


def seed_points(rows, beta_nominal, f_r_nominal, dt_s, delay_max, f_r_range, margin) -> list:
    """Three seed runs a row that bracket the tongue whatever the truth within the ranges.

    Below the lowest predicted lower edge, in the middle, above the highest
    upper edge: the nominal sampled edges (`stability.sampled_edges_many`) at
    every delay 0..delay_max, moved out by the relative range of f_r and the
    margin [wbar].

    Returns
    -------
    list of (wbar, abar), three a row (low, middle, high).

    Raises
    ------
    ValueError
        A row below the nominal tongue's tip at some delay.
    """
    lows, highs = [], []
    for d in range(int(delay_max) + 1):
        b = sampled_edges_many(rows, beta_nominal, f_r_nominal, dt_s, delay_steps=d)
        lows.append(b.wbar_low[0])
        highs.append(b.wbar_high[0])
    lo, hi = np.array(lows), np.array(highs)
    pts = []
    for j, a in enumerate(rows):
        if not np.all(np.isfinite(lo[:, j])) or not np.all(np.isfinite(hi[:, j])):
            raise ValueError(
                f"rows: abar = {a:g} is below the nominal tongue's tip at some delay "
                f"0..{int(delay_max)}; expected rows with two edges"
            )
        w_lo = float(np.min(lo[:, j])) * (1 - f_r_range) - margin
        w_hi = float(np.max(hi[:, j])) * (1 + f_r_range) + margin
        mid = 0.5 * float(lo[0, j] + hi[0, j])
        pts += [(w_lo, float(a)), (mid, float(a)), (w_hi, float(a))]
    return pts


def edges_measured(edge_w, edge_a, data: TongueData, evidence: str, near: float = 0.03) -> bool:
    """Every edge has a run within ``near`` [wbar] of it on its row that entered by its rate.

    A run of the quantisation zone (`TongueData.quantised`) counts: its rate
    enters as a censored bound.

    Parameters
    ----------
    edge_w, edge_a : ndarray, shape (e,)
        The predicted edges on the nominal axes (`ident.tongue_points.edge_points`).
    data : TongueData
    evidence : {"labels", "growth"}
        With "labels" no run enters by its rate: always True.
    near : float

    Returns
    -------
    bool
    """
    if evidence != "growth":
        return True
    st, g, se, x = _evidence_arrays(data, None, evidence)
    # a run of an undithered encoder's quantisation zone is censored evidence of its rate
    by_g = _by_growth(st, g, se, evidence, x, _saturated(data)) | data.quantised()
    close = np.abs(data.wbar[None, :] - np.asarray(edge_w)[:, None]) <= near
    close &= np.isclose(data.abar[None, :], np.asarray(edge_a)[:, None]) & by_g[None, :]
    return bool(close.any(axis=1).all())
